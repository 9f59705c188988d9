"""Pipeline layer: the one frame builder (scans use it too), the caches, the isolated extractor
runner, scoring, the main job, scans and range images, calibration fits, experiments, sweeps.
Imports the render and model layers, ``extractors`` and the leaves."""
