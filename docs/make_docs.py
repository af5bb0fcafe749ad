"""Regenerate the generated parts of the docs.

    python docs/make_docs.py            # rewrite the parameter tables of docs/techniques/*.md
    python docs/make_docs.py --check    # exit 1 if a table is out of date (tests/test_docs.py)
    python docs/make_docs.py --figures  # render docs/figures/<technique>.png (not committed)

The tables come from ``shadowlab.vocab.params.TECHNIQUE_PARAMS``, the one list of parameters,
defaults, units and ranges.
"""
from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
BLOCK = re.compile(r"(<!-- params:begin (\w+) -->\n)(.*?)(<!-- params:end -->)", re.S)


def param_table(name: str) -> str:
    from shadowlab.vocab.params import TECHNIQUE_PARAMS

    spec = TECHNIQUE_PARAMS[name]
    if not spec:
        return "None: the plain test has no knobs.\n"
    rows = ["| parameter | default | unit | range | meaning |", "| --- | --- | --- | --- | --- |"]
    for key, p in spec.items():
        if p.choices:
            allowed = " / ".join(f"`{c}`" for c in p.choices)
        elif p.boolean:
            allowed = "true / false"
        else:
            lo = "" if p.lo is None else (f"> {_num(p.lo)}" if p.lo_open else f">= {_num(p.lo)}")
            hi = "" if p.hi is None else f"<= {_num(p.hi)}"
            allowed = ", ".join(x for x in (lo, hi, "odd" if p.odd else "", "integer" if p.integer else "") if x)
        default = "the scene's" if p.default is None else f"`{p.default!r}`".replace("'", '"')
        rows.append(f"| `{key}` | {default} | {p.unit} | {allowed} | {p.doc} |")
    return "\n".join(rows) + "\n"


def _num(x) -> str:
    """A bound as written in the tables: integers as they are, floats shortest (1e+12 as 1e12)."""
    if isinstance(x, int):
        return str(x)
    return f"{x:g}".replace("e+", "e")


def updated(text: str) -> str:
    return BLOCK.sub(lambda m: m.group(1) + param_table(m.group(2)) + m.group(4), text)


def pages():
    return sorted((DOCS / "techniques").glob("*.md"))


def render_figures(out: Path) -> None:
    import imageio.v3 as iio
    import shadowlab as sl
    from shadowlab.demo import demo_scene
    from shadowlab.core.shading import to_srgb8

    out.mkdir(parents=True, exist_ok=True)
    scene = demo_scene(width=960, height=540)
    sm, gb = sl.render_shadow_map(scene), sl.render_gbuffer(scene)
    for name in sl.technique_names():
        image = sl.shade(scene, gb, sl.visibility(gb, sm, name))
        iio.imwrite(out / f"{name}.png", to_srgb8(image))
        print("wrote", out / f"{name}.png")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true", help="fail if a generated table is out of date")
    parser.add_argument("--figures", action="store_true", help="render the technique pictures")
    args = parser.parse_args(argv)
    stale = []
    for page in pages():
        text = page.read_text()
        new = updated(text)
        if new != text:
            stale.append(page.name)
            if not args.check:
                page.write_text(new)
    if args.check and stale:
        print("out of date:", ", ".join(stale), "(run python docs/make_docs.py)", file=sys.stderr)
        return 1
    if args.figures:
        render_figures(DOCS / "figures")
    return 0


if __name__ == "__main__":
    sys.exit(main())
