"""Model layer (numpy only, no Mitsuba): camera geometry, sensor model, calibration maps, CRLB, the
truth table. Imports only the leaves (``bench.fileio``, ``bench.jsonutil``)."""
