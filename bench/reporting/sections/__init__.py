"""One module per section of the comparison report, each a ``*_section(doc, ...)`` writing its
blocks into a :class:`bench.reporting.document.Document`, in page order: ``summary``, ``scene``
(with its score table from ``score_table``), ``scan``, ``experiments``, ``perf``, ``provenance``.
"""
