"""bench/pipeline/isolation: running untrusted extractors in limited worker processes.

The defaults of an isolated call's limits live here, once, so that :class:`~bench.pipeline.
isolation.runner.ExtractorRunner` and the CLI's ``--timeout`` / ``--memory-limit`` agree without
the CLI importing the runner (numpy) at start-up.
"""

#: Seconds an isolated extractor call may take before it is stopped.
DEFAULT_TIMEOUT_S = 30.0
#: MiB of address space an isolated extractor call may add to its worker's footprint.
DEFAULT_MEMORY_MB = 2048
