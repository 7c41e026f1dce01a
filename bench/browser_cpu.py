"""CPU of a report page rendered as the tests render it, per browser program and flags.

Each configuration (a Chromium program, flags added to ``tests/browser.py``'s ``FLAGS``, and
optionally a change to the page) runs in a child process of this one, which is a child
subreaper (as ``bench/cpu_tree.py``): the child starts one browser (``tests/browser.Chromium``),
renders the page ``--renders`` times exactly as ``tests/test_report.py``'s ``render`` does (the
probe-instrumented copy, 1400 × 3000 px, the probe's element awaited), asserts what the report
tests assert of a full report (``assert_clean``: no console error, no external load, every plot
and its SVG layers, the layout checks), reads the WebGL renderer of every 3-D scene (null: no
WebGL context) on one more load, and closes the browser. Measured, CPU seconds (user + sys):
each render (the browser's process group from ``/proc``, with the children its zygotes reaped)
and the whole tree (every descendant, reaped here: the driver's Python and the extra load
included). The configurations take turns, ``--rounds`` times, so that the shared machine's
load falls on all alike; the least over the rounds is printed, and the median render.

Usage: ``.venv/bin/python bench/browser_cpu.py [--page report.html] [--renders 3]
[--rounds 2] [--config NAME ...] [--json]``; without ``--page`` a ``volmap demo --seed 1`` is
made in a temporary folder first.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from cpu_tree import become_subreaper, run_tree  # bench/, this script's folder

ROOT = Path(__file__).resolve().parents[1]

#: The page's plotly set to draw its 3-D scenes at 1 device pixel per CSS pixel (plotly's
#: ``plotGlPixelRatio``, 2 by default): not the report volmap writes, only to measure what the
#: WebGL scenes' software rendering costs.
GL_RATIO_1 = """<script>(function () { var p;
  Object.defineProperty(window, "Plotly", {configurable: true, get: function () { return p; },
    set: function (v) {
      p = v; if (v && v.setPlotConfig) v.setPlotConfig({plotGlPixelRatio: 1}); }});
})();</script>"""

#: name -> (program, flags added to tests/browser.py's FLAGS, text put after the page's <head>)
CONFIGS: dict[str, tuple[str, tuple[str, ...], str]] = {
    "chromium": ("chromium", (), ""),
    "headless-shell": ("/usr/lib/chromium/chromium-headless-shell", (), ""),
    "headless-shell, in-process GPU": (
        "/usr/lib/chromium/chromium-headless-shell", ("--in-process-gpu",), ""),
    "headless-shell, 3-D at pixel ratio 1": (
        "/usr/lib/chromium/chromium-headless-shell", (), GL_RATIO_1),
}

SCENES_JS = """JSON.stringify(Array.from(document.querySelectorAll('.gl-container canvas'))
  .map(function (c) {
    var g = c.getContext('webgl') || c.getContext('experimental-webgl');
    var e = g && g.getExtension('WEBGL_debug_renderer_info');
    return g ? (e ? g.getParameter(e.UNMASKED_RENDERER_WEBGL) : g.getParameter(g.RENDERER))
             : null; }))"""
"""The WebGL renderer of each 3-D scene's canvas (null: no WebGL context)."""


def child(name: str, page: Path, renders: int, record: Path) -> None:
    """Render ``page`` ``renders`` times with configuration ``name``; write the CPU figures."""
    sys.path.insert(0, str(ROOT / "tests"))
    sys.path.insert(0, str(ROOT))
    import browser
    import test_report

    program, added, head = CONFIGS[name]
    browser.FLAGS = (*browser.FLAGS, *added)
    executable = shutil.which(program)
    if executable is None:
        record.write_text(json.dumps({"missing": program}))
        return
    out: dict = {"renders": []}
    with tempfile.TemporaryDirectory() as tmp:
        if head:
            changed = Path(tmp) / page.name
            changed.write_text(page.read_text(encoding="utf-8").replace("<head>", "<head>" + head,
                                                                        1), encoding="utf-8")
            page = changed
        t0 = time.monotonic()
        b = browser.Chromium(executable, Path(tmp) / "profile")
        out["version"] = b.version
        out["start"] = browser.group_cpu_seconds(b.process.pid)
        out["start_wall"] = time.monotonic() - t0
        try:
            for _ in range(renders):
                before, t0 = browser.group_cpu_seconds(b.process.pid), time.monotonic()
                probe = test_report.render(lambda: b, page, Path(tmp))
                out["renders"].append([browser.group_cpu_seconds(b.process.pid) - before,
                                       time.monotonic() - t0])
                test_report.assert_clean(probe, test_report.FULL_REPORT_PLOTS)
            tab = b.open(page.as_uri(), 1400, 3000)
            try:
                out["scenes"] = json.loads(tab.evaluate(
                    "new Promise(function (done) { setTimeout(function () { done("
                    + SCENES_JS + "); }, 1500); })"))
            finally:
                tab.close()
        finally:
            b.close()
    use = resource.getrusage(resource.RUSAGE_SELF)
    out["driver"] = use.ru_utime + use.ru_stime
    record.write_text(json.dumps(out))


def measure(name: str, page: Path, renders: int) -> dict:
    """One child for configuration ``name``: its figures and the CPU of its whole tree."""
    fd, record = tempfile.mkstemp(suffix=".json")
    os.close(fd)
    t0 = time.monotonic()
    status, user, system = run_tree([sys.executable, __file__, "--child", name, "--page",
                                     str(page), "--renders", str(renders), "--record", record])
    out = json.loads(Path(record).read_text() or "{}")
    os.unlink(record)
    if status:
        raise SystemExit(f"{name}: the child failed (exit status {status})")
    out["tree"] = user + system
    out["wall"] = time.monotonic() - t0
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--page", type=Path)
    ap.add_argument("--renders", type=int, default=3)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--config", action="append", choices=list(CONFIGS))
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--child")
    ap.add_argument("--record", type=Path)
    args = ap.parse_args()
    if args.child:
        child(args.child, args.page, args.renders, args.record)
        return
    become_subreaper()
    with tempfile.TemporaryDirectory() as tmp:
        page = args.page
        if page is None:
            page = Path(tmp) / "demo" / "report.html"
            subprocess.run([sys.executable, "-m", "app.cli", "demo", "--out", str(page.parent)],
                           cwd=ROOT, check=True, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL)
        names = args.config or list(CONFIGS)
        runs: dict[str, list[dict]] = {n: [] for n in names}
        for _ in range(args.rounds):
            for name in names:
                runs[name].append(measure(name, page.resolve(), args.renders))
    best = {}
    for name, rs in runs.items():
        if any("missing" in r for r in rs):
            best[name] = {"missing": rs[0]["missing"]}
            continue
        best[name] = {
            "version": rs[0]["version"],
            "start": min(r["start"] for r in rs),
            "render": min(min(c for c, _ in r["renders"]) for r in rs),
            "render_median": sorted(c for r in rs for c, _ in r["renders"])[
                sum(len(r["renders"]) for r in rs) // 2],
            "render_wall": min(min(w for _, w in r["renders"]) for r in rs),
            "tree": min(r["tree"] for r in rs),
            "driver": min(r["driver"] for r in rs),
            "scenes": sorted(set(map(str, rs[0]["scenes"]))),
        }
    if args.json:
        print(json.dumps(best, indent=1))
        return
    print(f"{args.renders} renders of {page.name} per browser, least of {args.rounds} rounds "
          f"(CPU s, user + sys; load {os.getloadavg()[0]:.1f})")
    print(f"{'configuration':38} {'start':>6} {'render':>7} {'median':>7} {'tree':>6} "
          f"{'wall/render':>11}  WebGL of the 3-D scenes")
    for name, b in best.items():
        if "missing" in b:
            print(f"{name:38} ({b['missing']} not installed)")
            continue
        print(f"{name:38} {b['start']:6.2f} {b['render']:7.2f} {b['render_median']:7.2f} "
              f"{b['tree']:6.2f} {b['render_wall']:11.2f}  {', '.join(b['scenes'])}")


if __name__ == "__main__":
    main()
