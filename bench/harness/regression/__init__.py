"""Rendered-image regression: low-spp renders compared statistically with stored goldens.

A render is Monte Carlo, so it is never compared pixel for pixel. A golden stores, for a small
window around the laser band of a scene (film crop window, so the geometry of the image is the
full frame's):

* the reference mean per pixel and channel (``laser``, ``ambient`` AOVs, W/(mm² sr)) from
  ``reference_passes`` independent passes at a high spp, with the variance of that mean (the
  reference is itself Monte Carlo);
* the variance of one pass at the *test* spp per pixel, from ``variance_passes`` independent
  passes (stratified samplers do not scale as 1/spp, so it is measured at the spp the test uses);
* the rows that ``cog`` and ``gaussian`` extract from the noise-free expected frame of the
  reference mean, and the per-column Monte Carlo std of those rows at the test spp;
* provenance: Mitsuba/Dr.Jit versions, variant, spp, seeds, window, scene hash.

A check renders ``test_passes`` passes at the test spp with seeds the golden did not use and
applies Welch's t-test per pixel: the test mean's variance (the golden's per-pass variance pooled
with the test's own sample variance, divided by the pass count) and the reference mean's variance
both enter, with Welch-Satterthwaite degrees of freedom. A variance floor relative to the
channel's signal scale keeps pixels that are exactly zero in both (outside the laser) from
dividing by zero. A pixel fails when its two-sided p-value is below the Šidák-corrected level
``1 - (1 - alpha)^(1/N)`` (N pixels in the channel); a channel passes when at least
``pass_fraction`` of its pixels pass (Mitsuba's own render tests use the same scheme). The
cheaper second gate compares the extracted rows with the stored ones within ``rows_sigmas``
times their Monte Carlo std.

The analytic ``textbook_profile`` has no Monte Carlo render: its golden holds the noise-free
expected counts (deterministic, compared to float32 precision) and the sensor-noise ensemble's
mean and variance per pixel over many seeds, tested the same way over a few other seeds.

Regenerate (after an intended change of the scenes, plugins or sensor model)::

    laserbench regression regenerate [NAME ...]
    LASERBENCH_REGEN_GOLDENS=1 pytest -m regression

``laserbench regression check`` and ``sensitivity`` print the verdicts and the measured
sensitivity to a 0.1 px laser shift and a 2 % power change. Goldens live in
``$LASERBENCH_GOLDENS`` when set, else in the checkout's ``tests/data/goldens``.

Modules: ``cases`` (what is compared), ``stats`` (the tests), ``rendering`` (passes, frames, rows),
``goldens`` (the stored references and their regeneration), ``check`` (a case against its golden,
the sensitivity probe, diagnostics).
"""

from bench.harness.regression.cases import (
    CASES,
    CHANNELS,
    REFERENCE_SEED_BASE,
    ROOT,
    VARIANCE_SEED_BASE,
    AnalyticCase,
    RenderCase,
)
from bench.harness.regression.check import (
    CaseResult,
    RowsVerdict,
    check,
    check_render_case,
    check_textbook_case,
    rows_gate,
    sensitivity,
    write_diagnostics,
)
from bench.harness.regression.goldens import (
    GOLDEN_FORMAT,
    Golden,
    generate,
    generate_render_golden,
    generate_textbook_golden,
    golden_dir,
    golden_path,
    regenerate,
)
from bench.harness.regression.rendering import (
    expected_frames,
    extract_rows,
    laser_shift_for_rows,
    load_case,
    render_passes,
    scene_dict,
    textbook_frames,
)
from bench.harness.regression.stats import ChannelVerdict, compare_means, sidak_alpha, welch_t

__all__ = [
    "CASES",
    "CHANNELS",
    "GOLDEN_FORMAT",
    "REFERENCE_SEED_BASE",
    "ROOT",
    "VARIANCE_SEED_BASE",
    "AnalyticCase",
    "CaseResult",
    "ChannelVerdict",
    "Golden",
    "RenderCase",
    "RowsVerdict",
    "check",
    "check_render_case",
    "check_textbook_case",
    "compare_means",
    "expected_frames",
    "extract_rows",
    "generate",
    "generate_render_golden",
    "generate_textbook_golden",
    "golden_dir",
    "golden_path",
    "laser_shift_for_rows",
    "load_case",
    "regenerate",
    "render_passes",
    "rows_gate",
    "scene_dict",
    "sensitivity",
    "sidak_alpha",
    "textbook_frames",
    "welch_t",
    "write_diagnostics",
]
