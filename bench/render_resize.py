"""A report page laid out again at another width against the page loaded at that width.

tests/test_report.py's :class:`View` reads a page at several widths on one load: the viewport
changed (``Emulation.setDeviceMetricsOverride``) and every plot laid out again (plotly's
``Plots.resize``). Here, for a page, both ways in one browser: loaded fresh at each width, and
loaded once at ``--first`` then laid out at each width in turn. Compared: every field of the
probe (what the tests assert on: tests/test_report.py ``render``) and the box of every element
of every plot (each SVG text, legend, colour bar, title, annotation, 3-D scene and plot, in CSS
px, rounded to 0.01 px), and the page's height. Measured: the CPU seconds (user + sys) of the
browser's process group (tests/browser.py ``group_cpu_seconds``) for each load and each
relayout; the two ways take turns ``--rounds`` times (a shared machine), the least printed.

Usage: ``.venv/bin/python bench/render_resize.py [--page report.html] [--widths 1024 1920]
[--first 1400] [--rounds 2] [--own-gl-ratio]``; without ``--page`` a ``volmap demo --seed 1``
is made in a temporary folder first and its report.html used.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))

GEOMETRY = """JSON.stringify({height: document.documentElement.scrollHeight,
  plots: Array.prototype.map.call(document.querySelectorAll(".js-plotly-plot"), function (gd) {
    var sel = "text, .legend, .colorbar, .gtitle, .annotation, .gl-container, .main-svg";
    return [gd.getBoundingClientRect()].concat(Array.prototype.map.call(
      gd.querySelectorAll(sel), function (e) { return e.getBoundingClientRect(); }))
      .map(function (r) { return [r.left, r.top, r.width, r.height].map(function (v) {
        return Math.round(v * 100) / 100; }); }); })})"""
"""The page's height and, per plot, the box of the plot and of each of its elements (CSS px)."""


RESIZED = """new Promise(function (done, fail) {
  var plots = Array.prototype.slice.call(document.querySelectorAll(".js-plotly-plot"));
  Promise.all(plots.map(function (gd) { return Plotly.Plots.resize(gd); })).then(function () {
    setTimeout(function () { done(volmapProbe()); }, 1000); }, fail); })"""
"""``--method resize``: plotly's own relayout at the new width (what the page's ``responsive``
config runs on a window resize), then the probe 1 s later."""


def relaid_by_plotly(view, width: int) -> dict:
    """``view`` (tests/test_report.py ``View``) at ``width`` by plotly's relayout."""
    view.tab.call("Emulation.setDeviceMetricsOverride", {"width": width, "height": 3000,
                                                         "deviceScaleFactor": 1, "mobile": False})
    view.width = width
    return json.loads(view.tab.evaluate(RESIZED))


def main() -> None:
    import browser
    import test_report

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--page", type=Path)
    ap.add_argument("--widths", type=int, nargs="+", default=[1024, 1920])
    ap.add_argument("--first", type=int, default=1400)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--own-gl-ratio", action="store_true")
    ap.add_argument("--method", choices=("redraw", "resize"), default="redraw",
                    help="redraw: the tests' View.at (every figure drawn again); resize: "
                    "plotly's relayout (Plots.resize)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        page = args.page
        if page is None:
            subprocess.run([sys.executable, "-m", "app.cli", "demo", "--out", str(tmp / "demo"),
                            "--seed", "1"], check=True, capture_output=True, cwd=ROOT)
            page = tmp / "demo" / "report.html"
        text = page.read_text(encoding="utf-8")
        head = test_report.PROBE_HEAD + ("" if args.own_gl_ratio else test_report.GL_RATIO_1)
        head += test_report.RECORD_FIGURES
        probed = tmp / "probed.html"
        probed.write_text(text.replace("<head>", "<head>" + head, 1)
                          .replace("</body>", test_report.PROBE_TAIL + "</body>", 1),
                          encoding="utf-8")
        b = browser.Chromium(browser.CHROMIUM, tmp / "profile")
        cpu = {"load": [], "relayout": [], "fresh": []}
        same = True

        def seconds() -> float:
            return browser.group_cpu_seconds(b.process.pid)

        try:
            for _ in range(args.rounds):
                fresh = {}
                for w in args.widths:
                    c0 = seconds()
                    v = test_report.View(b, probed, w)
                    fresh[w] = (v.at(w), json.loads(v.tab.evaluate(GEOMETRY)))
                    cpu["fresh"].append(seconds() - c0)
                    v.close()
                c0 = seconds()
                v = test_report.View(b, probed, args.first)
                v.at(args.first)
                cpu["load"].append(seconds() - c0)
                for w in args.widths:
                    c0 = seconds()
                    relaid = (v.at(w) if args.method == "redraw" else relaid_by_plotly(v, w),
                              json.loads(v.tab.evaluate(GEOMETRY)))
                    cpu["relayout"].append(seconds() - c0)
                    for what, a, r in (("probe", fresh[w][0], relaid[0]),
                                       ("boxes", fresh[w][1], relaid[1])):
                        if a != r:
                            same = False
                            keys = [k for k in a if a[k] != r.get(k)] if what == "probe" else \
                                [i for i, (x, y) in enumerate(zip(a["plots"], r["plots"],
                                                                  strict=True)) if x != y]
                            print(f"{w} px: the {what} differs ({keys})")
                            if what == "boxes":
                                for i in keys:
                                    x, y = a["plots"][i], r["plots"][i]
                                    print(f"  plot {i}: {len(x)} / {len(y)} boxes;", [
                                        (j, p, q) for j, (p, q) in enumerate(zip(x, y, strict=True))
                                        if p != q][:8])
                    n = sum(len(p) for p in relaid[1]["plots"])
                    print(f"{w} px: {n} boxes in {len(relaid[1]['plots'])} plots, page "
                          f"{relaid[1]['height']} px high, {len(relaid[0]['layout']['plots'])} "
                          f"plots probed")
                v.close()
        finally:
            b.close()
    ratio = "the page's own" if args.own_gl_ratio else "1"
    print(f"{page.name}, 3-D at pixel ratio {ratio}, least of {args.rounds} rounds, CPU s of "
          f"the browser: load at {args.first} px {min(cpu['load']):.2f}, relayout to "
          f"another width {min(cpu['relayout']):.2f} (median "
          f"{sorted(cpu['relayout'])[len(cpu['relayout']) // 2]:.2f}), fresh load at that width "
          f"{min(cpu['fresh']):.2f} (median {sorted(cpu['fresh'])[len(cpu['fresh']) // 2]:.2f})")
    print("the same both ways: probe fields and boxes" if same else "NOT the same")
    sys.exit(0 if same else 1)


if __name__ == "__main__":
    main()
