"""Generated malformed scene inputs for ``laserbench render`` (deterministic mutations).

Every case is a scene file built from ``scenes/profile_target.xml`` (meshes referenced by
absolute path) or a small Python scene, plus what it must do:

* ``expect="fail"``: truly malformed; ``laserbench render`` must end with exit code != 0, exactly
  one stderr line starting ``laserbench: error:``, no traceback and no output files;
  ``needs_line``: a parse error whose message must keep the line number;
* ``expect="either"``: a mutation that may still be a valid scene (e.g. a huge but legal
  number): it either renders (exit 0, every output present) or fails cleanly as above.

``python -m tests.stress.hostile_scenes FOLDER`` writes the cases (for a look at them).
"""

from __future__ import annotations

import dataclasses
import random
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
XML = (
    (ROOT / "scenes" / "profile_target.xml")
    .read_text()
    .replace('value="meshes/', f'value="{ROOT}/scenes/meshes/')
)
OUTPUTS = ("frame.png", "radiance.exr", "truth.csv", "meta.json", "calibration.json")


@dataclasses.dataclass(frozen=True)
class HostileCase:
    """One generated input.

    Attributes
    ----------
    id : str
        Family and what was done, e.g. ``truncate@1234``.
    suffix : str
        ``.xml`` or ``.py``.
    content : bytes
    expect : str
        ``fail`` or ``either``.
    needs_line : bool
        The error must mention the line (XML parse errors).
    fast : bool
        Render with ``--spp 1`` (XML only) so that valid mutations are quick; False for cases about
        the scene's own spp, which the option would override.
    """

    id: str
    suffix: str
    content: bytes
    expect: str = "fail"
    needs_line: bool = False
    fast: bool = True


def _tags(text: str) -> list[re.Match]:
    return list(re.finditer(r"<(/?)([A-Za-z_][\w]*)([^<>]*?)(/?)>", text))


def _attributes(text: str) -> list[re.Match]:
    return [m for m in re.finditer(r'\s(\w+)="([^"]*)"', text) if not _in_comment(text, m.start())]


def _in_comment(text: str, pos: int) -> bool:
    return text.rfind("<!--", 0, pos) > text.rfind("-->", 0, pos)


def _numeric_values(text: str) -> list[re.Match]:
    """``value="..."`` attributes of float/integer properties (not defaults, not matrices)."""
    out = []
    for m in re.finditer(r'<(float|integer) name="(\w+)" value="([^"$]*)"', text):
        out.append(m)
    return out


def _replace_span(text: str, start: int, end: int, new: str) -> str:
    return text[:start] + new + text[end:]


def xml_cases(rng: random.Random) -> list[HostileCase]:
    text = XML
    cases: list[HostileCase] = []
    body_start = text.index("<scene")

    def add(id_, content, expect="fail", needs_line=False):
        data = content.encode() if isinstance(content, str) else content
        fast = not any(key in id_ for key in ("spp", "default-", "sampler"))
        cases.append(HostileCase(id_, ".xml", data, expect, needs_line, fast))

    # 1. Truncated files: the document never closes.
    for cut in sorted(rng.sample(range(body_start + 5, len(text) - 12), 30)):
        add(f"truncate@{cut}", text[:cut], needs_line=True)
    add("truncate@0 (empty file)", "", needs_line=True)

    # 2. Broken tags: a lost '<' or '>', a stray '<', a mismatched or misspelt closing tag.
    tags = [t for t in _tags(text) if t.start() >= body_start]
    for t in rng.sample(tags, 8):
        add(f"tag-lost-gt@{t.start()}", _replace_span(text, t.end() - 1, t.end(), ""), needs_line=True)
    for t in rng.sample(tags, 6):
        add(f"tag-stray-lt@{t.start()}", _replace_span(text, t.start(), t.start(), "<"), needs_line=True)
    closers = [t for t in tags if t.group(1) == "/"]
    for t in rng.sample(closers, 6):
        add(
            f"tag-close-mismatch@{t.start()}",
            _replace_span(text, t.start(2), t.end(2), t.group(2) + "x"),
            needs_line=True,
        )
    for t in rng.sample([t for t in tags if t.group(3).strip()], 5):
        # A duplicated attribute is not well-formed XML.
        dup = t.group(3).split()[0]
        add(
            f"tag-duplicate-attribute@{t.start()}",
            _replace_span(text, t.end(3), t.end(3), " " + dup),
            needs_line=True,
        )

    # 3. Binary garbage, NUL bytes, invalid UTF-8.
    for i in range(8):
        add(f"garbage-random-{i}", bytes(rng.randrange(256) for _ in range(rng.randrange(1, 3000))))
    for _ in range(4):
        pos = rng.randrange(body_start, len(text))
        add(f"garbage-nul@{pos}", text[:pos].encode() + b"\x00\x00" + text[pos:].encode(), needs_line=True)
    for _ in range(4):
        m = rng.choice(_attributes(text))
        add(
            f"garbage-bad-utf8-in-{m.group(1)}@{m.start()}",
            text[: m.start(2)].encode() + b"\xff\xfe\xc3" + text[m.start(2) :].encode(),
        )
    add("garbage-png-header", b"\x89PNG\r\n\x1a\n" + bytes(64))

    # 4. Deleted attributes (name/value/type of a random element).
    attrs = [
        m for m in _attributes(text) if m.start() > body_start and m.group(1) in ("name", "value", "type")
    ]
    for m in rng.sample(attrs, 40):
        # Deleting an attribute may leave a legal scene (e.g. an unnamed transform); "either".
        add(f"delete-attr-{m.group(1)}@{m.start()}", _replace_span(text, m.start(), m.end(), ""), "either")

    # 5. Wrong types and units in numeric properties.
    nums = _numeric_values(text)
    bad_values = ["abc", "1,5", "", "0x1G", "--1", "1e", "one", "1.5.2", "[]", "true"]
    for m in rng.sample(nums, min(len(nums), 14)):
        for bad in rng.sample(bad_values, 2):
            add(f"wrong-type-{m.group(2)}={bad!r}", _replace_span(text, m.start(3), m.end(3), bad))
    units = ["deg", "um", "mm", "W", " mW", "%", "px"]
    for m in rng.sample(nums, 14):
        unit = rng.choice(units)
        add(f"wrong-unit-{m.group(2)}={m.group(3)}{unit}", _replace_span(text, m.end(3), m.end(3), unit))
    for m in [m for m in nums if m.group(1) == "integer"]:
        add(f"integer-as-float-{m.group(2)}=1.5", _replace_span(text, m.start(3), m.end(3), "1.5"))

    # 6. Huge, non-finite, negative and zero numbers: may be legal; either renders or fails cleanly.
    extremes = ["1e309", "-1e309", "1e40", "-1e40", "nan", "inf", "-inf", "0", "-1", "1e-45"]
    for m in rng.sample(nums, 16):
        for bad in rng.sample(extremes, 2):
            add(f"extreme-{m.group(2)}={bad}", _replace_span(text, m.start(3), m.end(3), bad), "either")
    for d in re.finditer(r'<default name="(\w+)" value="([^"]*)"', text):
        bad = rng.choice(["abc", "1e309", "-5", ""])
        add(f"default-{d.group(1)}={bad!r}", _replace_span(text, d.start(2), d.end(2), bad), "either")

    # 7. Unknown plugins.
    for t in [m for m in re.finditer(r'<(\w+) type="(\w+)"', text) if m.start() > body_start]:
        add(
            f"unknown-plugin-{t.group(1)}:{t.group(2)}_bogus",
            _replace_span(text, t.end(2), t.end(2), "_bogus"),
        )

    # 8. Misspelt parameter names (Mitsuba rejects unreferenced properties).
    names = [m for m in re.finditer(r'<(float|integer|string|boolean|spectrum) name="(\w+)"', text)]
    for m in rng.sample(names, 20):
        add(f"misspelt-{m.group(2)}x", _replace_span(text, m.end(2), m.end(2), "x"))

    # 9. Missing required parts and broken references.
    def drop(pattern, id_, expect="fail"):
        m = re.search(pattern, text, flags=re.S)
        assert m, pattern
        add(id_, _replace_span(text, m.start(), m.end(), ""), expect)

    drop(r"<sensor .*?</sensor>", "missing-sensor")
    drop(r'<emitter type="laser_sheet">.*?</emitter>', "missing-laser")
    drop(r"<film .*?</film>", "missing-film", "either")
    drop(r"<sampler .*?</sampler>", "missing-sampler", "either")
    drop(
        r'<transform name="to_world">\s*<matrix [^>]*/>\s*</transform>', "missing-sensor-transform", "either"
    )
    drop(r'<default name="spp" value="16"/>', "missing-default-spp")
    drop(r'<default name="tilt" [^>]*/>', "missing-default-tilt")
    add("mesh-file-missing", text.replace("profile_target_belt.ply", "no_such_mesh.ply"))
    add(
        "mesh-file-is-xml",
        text.replace(
            f"{ROOT}/scenes/meshes/profile_target_belt.ply", str(ROOT / "scenes" / "profile_target.xml")
        ),
    )
    add("undefined-reference", text.replace('value="$laser_power"', 'value="$laser_pwr"'))
    add("reference-without-default", text.replace('<default name="laser_power" value="0.01"/>', ""))
    add(
        "wrong-root-tag", text.replace("<scene version", "<scenery version").replace("</scene>", "</scenery>")
    )
    add("no-version", text.replace('<scene version="3.0.0">', "<scene>"), "either")
    add("future-version", text.replace('version="3.0.0"', 'version="99.0.0"'), "either")
    add("bad-version", text.replace('version="3.0.0"', 'version="three"'))
    add("two-roots", text + '\n<scene version="3.0.0"/>\n', needs_line=True)
    add(
        "text-in-float",
        text.replace(
            '<float name="fan_angle" value="60"/>', '<float name="fan_angle" value="60">sixty</float>'
        ),
        "either",
    )
    add("nested-scene", text.replace("<integrator", '<scene version="3.0.0"/><integrator', 1))
    add(
        "entity-bomb",
        '<?xml version="1.0"?>\n<!DOCTYPE s [<!ENTITY a "aaaaaaaaaa">'
        '<!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;">]>\n'
        + text.split("?>", 1)[1].replace("<scene ", '<scene x="&b;" ', 1),
        "either",
    )
    add("matrix-too-short", re.sub(r'<matrix value="[^"]*"', '<matrix value="1 0 0 0"', text, count=1))
    add(
        "matrix-singular",
        re.sub(r'<matrix value="[^"]*"', '<matrix value="' + " ".join(["0"] * 16) + '"', text, count=1),
    )
    add(
        "width-negative",
        text.replace('<integer name="width" value="640"/>', '<integer name="width" value="-640"/>'),
    )
    add(
        "height-zero",
        text.replace('<integer name="height" value="480"/>', '<integer name="height" value="0"/>'),
    )
    add("bits-9", text.replace('<integer name="bits" value="8"/>', '<integer name="bits" value="9"/>'))
    add("exposure-zero", text.replace('value="$exposure_time_us"', 'value="0"'))
    add(
        "qe-above-one",
        text.replace(
            '<float name="quantum_efficiency" value="0.6"/>', '<float name="quantum_efficiency" value="1.6"/>'
        ),
    )
    add("tilt-60", text.replace('value="$tilt"', 'value="60"'))
    add("spp-zero", text.replace('<default name="spp" value="16"/>', '<default name="spp" value="0"/>'))
    add("sampler-count-negative", text.replace('value="$spp"', 'value="-4"'))
    return cases


PY_SCENES = {
    "syntax-error": "DEFAULTS = {\ndef scene(:\n",
    "raises-at-import": "raise RuntimeError('broken on purpose')\n",
    "sys-exit-at-import": "import sys\nsys.exit(3)\n",
    "keyboard-interrupt-at-import": "raise KeyboardInterrupt\n",
    "missing-scene-function": "DEFAULTS = {}\n",
    "scene-not-callable": "DEFAULTS = {}\nscene = 3\n",
    "scene-raises": "DEFAULTS = {}\ndef scene(**p):\n    raise ValueError('no scene today')\n",
    "scene-returns-none": "DEFAULTS = {}\ndef scene(**p):\n    return None\n",
    "scene-returns-list": "DEFAULTS = {}\ndef scene(**p):\n    return [1, 2, 3]\n",
    "scene-without-sensor": "DEFAULTS = {}\ndef scene(**p):\n    return {'type': 'scene'}\n",
    "scene-unknown-plugin": (
        "DEFAULTS = {}\ndef scene(**p):\n    return {'type': 'scene', 's': {'type': 'bogus_plugin'}}\n"
    ),
    "scene-recursion": "DEFAULTS = {}\ndef scene(**p):\n    return scene(**p)\n",
    "defaults-not-dict": "DEFAULTS = 5\ndef scene(**p):\n    return {'type': 'scene'}\n",
    "binary-garbage": "\x00\x01\x02garbage\xff",
}


def python_cases() -> list[HostileCase]:
    return [
        HostileCase(f"python-{k}", ".py", v.encode("utf-8", "surrogatepass")) for k, v in PY_SCENES.items()
    ]


def all_cases(seed: int = 20240613) -> list[HostileCase]:
    """Every generated case (deterministic for a seed)."""
    return xml_cases(random.Random(seed)) + python_cases()


if __name__ == "__main__":
    folder = Path(sys.argv[1])
    folder.mkdir(parents=True, exist_ok=True)
    for i, case in enumerate(all_cases()):
        (folder / f"{i:03d}{case.suffix}").write_bytes(case.content)
    print(f"{len(all_cases())} cases in {folder}")
