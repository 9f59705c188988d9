#!/usr/bin/env python3
"""Check in a real headless browser that a report page renders with every image present.

Usage::

    python tools/check_report_browser.py RESULTS/report.html [--screenshot out.png] [--browser chromium]

Two headless Chromium runs on a copy of the page with a small checker script appended (the report
itself stays untouched):

1. ``--dump-dom``: after the load event the checker records, for every ``<img>``, whether its
   ``src`` is a non-empty ``data:`` URI, whether it decoded (``complete`` and ``naturalWidth > 0``)
   and where it sits on the page; plus the page height and any external ``src``/``href``. The
   result is written as JSON into a ``<pre id="lb-check">`` element, read back from the dump.
2. ``--screenshot`` at the page's full height (capped): the screenshot must not be blank, and
   every image region inside it must show structure (pixel spread), not a flat fill.

Exit status 0 when everything holds; otherwise one ``FAIL:`` line per problem and exit 1
(2 for bad usage or no browser). The last line is a summary.
"""

from __future__ import annotations

import argparse
import html
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

#: Width of the browser window, CSS px (the report's layout width plus margins).
WINDOW_WIDTH = 1400
#: Tallest screenshot taken, px (Chromium's headless surface limit is ~16k).
MAX_HEIGHT = 16000
#: A region with a grey-level standard deviation below this is a flat fill, not a figure.
MIN_REGION_STD = 4.0
#: Share of non-white pixels a rendered report must exceed.
MIN_INK_SHARE = 0.02

_CHECKER = """
<script>
window.addEventListener("load", function () {
  var out = {images: [], external: [], height: 0};
  var imgs = document.querySelectorAll("img");
  for (var i = 0; i < imgs.length; i++) {
    var im = imgs[i], src = im.getAttribute("src") || "", r = im.getBoundingClientRect();
    out.images.push({
      alt: im.getAttribute("alt") || "",
      data_uri: /^data:image\\/[a-z+]+;base64,./.test(src),
      src_chars: src.length,
      complete: im.complete,
      natural_width: im.naturalWidth,
      natural_height: im.naturalHeight,
      x: r.left + window.scrollX, y: r.top + window.scrollY, w: r.width, h: r.height
    });
  }
  var refs = document.querySelectorAll("[src],[href]");
  for (var j = 0; j < refs.length; j++) {
    var v = refs[j].getAttribute("src") || refs[j].getAttribute("href") || "";
    if (v && !/^data:/.test(v) && !/^#/.test(v)) out.external.push(v.slice(0, 80));
  }
  out.height = Math.ceil(document.documentElement.scrollHeight);
  var pre = document.createElement("pre");
  pre.id = "lb-check";
  pre.style.display = "none";
  pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
  document.title = "LB-CHECK-DONE";
});
</script>
"""


def find_browser(name: str | None = None) -> str | None:
    """Path of a Chromium executable (``name`` if given), or None."""
    for candidate in [name] if name else ["chromium", "chromium-browser", "google-chrome", "chrome"]:
        found = shutil.which(candidate) if candidate else None
        if found:
            return found
    return None


def _chromium(browser: str, args: list[str], profile: str, timeout: float) -> subprocess.CompletedProcess:
    flags = [
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--hide-scrollbars",
        f"--user-data-dir={profile}",
    ]
    return subprocess.run([browser, *flags, *args], capture_output=True, text=True, timeout=timeout)


def inspect_page(browser: str, page: Path, profile: str, timeout: float = 60.0) -> dict:
    """Load the page and return the checker's record (``images``, ``external``, ``height``)."""
    done = _chromium(
        browser,
        ["--virtual-time-budget=10000", f"--window-size={WINDOW_WIDTH},2000", "--dump-dom", page.as_uri()],
        profile,
        timeout,
    )
    match = re.search(r'<pre id="lb-check"[^>]*>(.*?)</pre>', done.stdout, re.S)
    if not match:
        tail = (done.stderr or "").strip().splitlines()[-3:]
        raise RuntimeError(
            f"the page's checker did not report (browser exit {done.returncode}): {' | '.join(tail)}"
        )
    return json.loads(html.unescape(match.group(1)))


def screenshot(browser: str, page: Path, out: Path, height: int, profile: str, timeout: float = 90.0) -> None:
    """Full-page screenshot ``out`` (PNG) at ``WINDOW_WIDTH`` x ``height``."""
    done = _chromium(
        browser,
        [
            "--virtual-time-budget=10000",
            f"--window-size={WINDOW_WIDTH},{height}",
            f"--screenshot={out}",
            page.as_uri(),
        ],
        profile,
        timeout,
    )
    if not out.is_file():
        raise RuntimeError(
            f"no screenshot written (browser exit {done.returncode}): {done.stderr.strip()[-300:]}"
        )


def check_screenshot(shot: Path, images: list[dict]) -> tuple[list[str], dict]:
    """Problems with the screenshot: blank page, flat image regions. Returns (problems, figures)."""
    import numpy as np
    from PIL import Image

    with Image.open(shot) as im:
        gray = np.asarray(im.convert("L"), dtype=np.float64)
    problems = []
    ink = float((gray < 240).mean())
    if gray.std() < MIN_REGION_STD or ink < MIN_INK_SHARE:
        problems.append(f"screenshot looks blank (std {gray.std():.1f}, non-white share {ink:.3f})")
    h, w = gray.shape
    checked = 0
    for i, img in enumerate(images):
        x0, y0 = int(img["x"]) + 2, int(img["y"]) + 2
        x1, y1 = int(img["x"] + img["w"]) - 2, int(img["y"] + img["h"]) - 2
        if img["w"] < 20 or img["h"] < 20:
            problems.append(
                f"image {i} ({img['alt']!r}) is displayed at only {img['w']:.0f} x {img['h']:.0f} px"
            )
            continue
        if y1 > h or x1 > w:
            continue  # below the captured height
        region = gray[y0:y1, x0:x1]
        checked += 1
        if region.size == 0 or region.std() < MIN_REGION_STD:
            problems.append(f"image {i} ({img['alt']!r}) renders as a flat region (std {region.std():.1f})")
    return problems, {"regions_checked": checked, "ink_share": ink, "size": (w, h)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("report", type=Path, help="report.html to check")
    parser.add_argument("--screenshot", type=Path, default=None, help="where to keep the screenshot (PNG)")
    parser.add_argument("--browser", default=None, help="browser executable (default: chromium on PATH)")
    parser.add_argument("--min-images", type=int, default=1, help="fail with fewer <img> elements than this")
    args = parser.parse_args(argv)
    if not args.report.is_file():
        print(f"check_report_browser: error: report {str(args.report)!r} not found", file=sys.stderr)
        return 2
    browser = find_browser(args.browser)
    if browser is None:
        print("check_report_browser: error: no Chromium found (apt-get install -y chromium)", file=sys.stderr)
        return 2

    problems: list[str] = []
    with tempfile.TemporaryDirectory(prefix="lb-report-check-") as tmp:
        tmp_dir = Path(tmp)
        page = tmp_dir / "page.html"
        text = args.report.read_text(encoding="utf-8")
        body_end = text.rfind("</body>")
        page.write_text(
            text[:body_end] + _CHECKER + text[body_end:] if body_end >= 0 else text + _CHECKER,
            encoding="utf-8",
        )
        profile = str(tmp_dir / "profile")
        os.makedirs(profile)
        try:
            record = inspect_page(browser, page, profile)
        except (RuntimeError, subprocess.TimeoutExpired, json.JSONDecodeError) as exc:
            print(f"FAIL: {exc}")
            print("check_report_browser: FAILED: the page could not be inspected")
            return 1
        images = record["images"]
        if len(images) < args.min_images:
            problems.append(f"page has {len(images)} <img> elements, expected >= {args.min_images}")
        for i, img in enumerate(images):
            if not img["data_uri"]:
                problems.append(f"image {i} ({img['alt']!r}) src is not a non-empty data: URI")
            if not (img["complete"] and img["natural_width"] > 0 and img["natural_height"] > 0):
                problems.append(
                    f"image {i} ({img['alt']!r}) did not decode (naturalWidth {img['natural_width']})"
                )
        for ref in record["external"]:
            problems.append(f"external reference {ref!r}")
        height = max(min(int(record["height"]) + 16, MAX_HEIGHT), 200)
        shot = args.screenshot or (tmp_dir / "screenshot.png")
        shot.parent.mkdir(parents=True, exist_ok=True)
        try:
            screenshot(browser, page, shot, height, profile)
        except (RuntimeError, subprocess.TimeoutExpired) as exc:
            print(f"FAIL: {exc}")
            print("check_report_browser: FAILED: no screenshot")
            return 1
        shot_problems, info = check_screenshot(shot, images)
        problems += shot_problems
    for p in problems:
        print(f"FAIL: {p}")
    decoded = sum(1 for i in images if i["complete"] and i["natural_width"] > 0)
    verdict = "ok" if not problems else "FAILED"
    shot_w, shot_h = info["size"]
    print(
        f"check_report_browser: {verdict}: {decoded}/{len(images)} images decoded, "
        f"{info['regions_checked']} image regions checked in a {shot_w}x{shot_h} screenshot "
        f"(page {record['height']} px tall), non-white share {info['ink_share']:.2f}"
    )
    return 0 if not problems else 1


if __name__ == "__main__":
    sys.exit(main())
