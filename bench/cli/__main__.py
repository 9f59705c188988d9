"""``python -m bench.cli``: the ``laserbench`` command."""

from bench.cli.main import main

main()
