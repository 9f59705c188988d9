"""``python -m bench.cli``: the ``laserbench`` command."""

from bench.cli.app import main

main()
