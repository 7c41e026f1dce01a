"""The two walks over nested JSON-like values that ``volmap report`` does most: as they were and
as they are, side by side in one process (docs/testing.md, "Suite time", session 10).

1. ``reports.html._typed_arrays``: every figure dict of a report copied with its numpy arrays
   as plotly's typed arrays, before ``plotly.io.to_html``. It called itself for every leaf of
   every list (the hover texts, the residuals' numbers); it now returns leaves as they are.
2. ``app.errormap.io._first_bad``: model.json's check for non-finite numbers and control
   characters, at every read of a map (the report reads it several times). It called itself
   for every number of the covariance (57² of them); finite numbers are now passed over.

Each: CPU ms per call (best of ``--repeat``) over the figures of a demo report (the figure
builders of reports/figures.py, called as the report calls them, recorded by wrapping
``figure_html``) and over the demo's model.json, and whether the results are equal.

Usage: ``.venv/bin/python bench/report_walks.py DEMO_FOLDER [--repeat 20]`` (a ``volmap demo
--out DEMO_FOLDER`` run).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


from timing import best


def old_typed_arrays(value):
    """reports.html._typed_arrays as it was (main at 31daa66)."""
    from _plotly_utils.utils import is_skipped_key, to_typed_array_spec

    if isinstance(value, dict):
        return {k: v if is_skipped_key(k) else to_typed_array_spec(v)
                if isinstance(v, np.ndarray) else old_typed_arrays(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [old_typed_arrays(v) for v in value]
    return value


def old_first_bad(node, key: str = ""):
    """app.errormap.io._first_bad as it was (main at 31daa66)."""
    from app.errormap.io import _bad_value
    from app.textcheck import printable

    why = _bad_value(node)
    if why:
        return key or "(top level)", why
    items = node.items() if isinstance(node, dict) else (
        enumerate(node) if isinstance(node, list) else ())
    for k, v in items:
        sub = f"{key}.{k}" if key and isinstance(k, str) else f"{key}[{k}]" if key else str(k)
        if isinstance(k, str) and _bad_value(k):
            shown = printable(k, 40)
            return (f"{key}.{shown}" if key else shown), f"key {_bad_value(k)}"
        found = old_first_bad(v, sub)
        if found:
            return found
    return None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("demo", type=Path)
    ap.add_argument("--repeat", type=int, default=20)
    args = ap.parse_args()

    import reports.html as html_module
    from app.errormap.io import _first_bad
    from reports.html import _typed_arrays, session_report

    figures: list[dict] = []
    own = html_module.figure_html

    def recording(fig, height=None):
        figures.append(fig)
        return own(fig, height)

    html_module.figure_html = recording
    session_report(args.demo / "session.h5")
    html_module.figure_html = own
    same = all(json.dumps(old_typed_arrays(f), default=str) ==
               json.dumps(_typed_arrays(f), default=str) for f in figures)
    t_old = best(lambda: [old_typed_arrays(f) for f in figures], args.repeat)
    t_new = best(lambda: [_typed_arrays(f) for f in figures], args.repeat)
    print(f"_typed_arrays, the report's {len(figures)} figures: old {t_old * 1e3:.1f} ms, new "
          f"{t_new * 1e3:.1f} ms (x{t_old / t_new:.1f}); equal: {same}")

    data = json.loads((args.demo / "map" / "model.json").read_text(encoding="utf-8"))
    bad = json.loads(json.dumps(data))
    bad["parameters"][-1]["value"] = math.nan
    same = old_first_bad(data) == _first_bad(data) and old_first_bad(bad) == _first_bad(bad)
    t_old = best(lambda: old_first_bad(data), args.repeat)
    t_new = best(lambda: _first_bad(data), args.repeat)
    print(f"_first_bad, the demo's model.json: old {t_old * 1e3:.2f} ms, new "
          f"{t_new * 1e3:.2f} ms (x{t_old / t_new:.1f}); equal (and on a NaN: "
          f"{_first_bad(bad)}): {same}")


if __name__ == "__main__":
    main()
