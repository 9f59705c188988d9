"""Reporting layer: tables, figures, the HTML/Markdown report, the perf report. Reads results;
never runs an extractor and never re-implements scoring. Imports the harness layer and below."""
