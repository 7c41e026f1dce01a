"""volmap report / compare / history, rendered in a real headless Chromium.

Data: two complete demo sessions (``volmap demo``, seeds 1 and 2: the same simulated machine,
new noise), shared with the whole test session (tests/conftest.py). The browser checks: every
expected plot rendered, no console error or uncaught exception, no resource fetched from anywhere
but the file itself; screenshots go to tests/artifacts/. Set VOLMAP_NO_CHROMIUM=1 to skip the
browser checks where no Chromium is installed (CI installs it: .ci/run).
"""

from __future__ import annotations

import hashlib
import html
import io
import json
import re
import shutil
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np
import pytest

from app.cli import main

ARTIFACTS = Path(__file__).parent / "artifacts"
EVIL_OPERATOR = "<script>alert(1)</script>"
EVIL_NOTES = "</script><img src=x onerror=alert(3)> & \"quotes\""
EVIL_MACHINE = "<b onmouseover=alert(4)>Evil CMM</b>"
EVIL_STATION = "S&1 <\"o'k\">"   # replaces S1: a station name with & < > " '
EVIL_POINT = "P<1>&\"a'b\""      # replaces P1-01@T1
EVIL_REPORT_ID = "R\"1\\</style><script>alert(5)</script>;}"  # ends a CSS string, rule, <style>
EVIL_CUSTOMER = "<img src=x onerror=alert(6)> Müller & Söhne \"GmbH\""
ENTITY = re.compile(r"&(?:[a-z]+|#x?[0-9a-f]+);", re.I)
"""An HTML entity left in text a reader sees: escaped twice somewhere."""
WIDTHS = (1024, 1400, 1920)
"""Window widths the layout is checked at (px)."""
FULL_REPORT_PLOTS = 12  # setup, residuals, corrections, vectors, 3 axes, squareness,
#                         volumetric, uncertainty, air, events


def volmap(*args: str) -> tuple[int, str]:
    """``volmap ARGS`` through the real entry point (app.cli.main); (exit status, stdout and
    stderr together)."""
    buf = io.StringIO()
    with redirect_stdout(buf), redirect_stderr(buf), pytest.raises(SystemExit) as info:
        main([str(a) for a in args])
    code = info.value.code
    return (0 if code is None else int(code)), buf.getvalue()


@pytest.fixture(scope="module")
def demo1(demo_run) -> Path:
    """The session's shared ``volmap demo --seed 1`` (tests/conftest.py; read-only)."""
    return demo_run(1).out


@pytest.fixture(scope="module")
def demo2(demo_run) -> Path:
    """The session's shared ``volmap demo --seed 2`` (tests/conftest.py; read-only)."""
    return demo_run(2).out


def _evil_rows(text: str) -> str:
    """The demo's measurement table with station S1 and point P1-01@T1 renamed to
    EVIL_STATION and EVIL_POINT (CSV-quoted as needed)."""
    import csv as csvmod

    rows = list(csvmod.reader(text.splitlines()))
    head = rows[0]
    out = io.StringIO()
    writer = csvmod.writer(out, lineterminator="\n")
    writer.writerow(head)
    for row in rows[1:]:
        r = dict(zip(head, row, strict=True))
        for k in ("station", "segment"):
            r[k] = EVIL_STATION if r[k] == "S1" else r[k]
        r["point"] = EVIL_POINT if r["point"] == "P1-01@T1" else r["point"]
        r["key"] = r["key"].replace("S1/", EVIL_STATION + "/").replace("P1-01@T1", EVIL_POINT)
        writer.writerow([r[k] for k in head])
    return out.getvalue()


@pytest.fixture(scope="module")
def evil_sessions(demo1, tmp_path_factory) -> tuple[Path, Path]:
    """Sessions imported from a CSV whose metadata, station and point names hold markup: one
    bare (observations only), one solved and mapped (volmap solve, volmap map with the demo's
    machine file), so that the names reach every table, label and hover text."""
    from app.measurements import read_measurements
    from app.session import export_csv, read_session, session_from_table

    root = tmp_path_factory.mktemp("evil")
    csv = root / "plain.csv"
    export_csv(demo1 / "session.h5", csv, overwrite=True)
    lines = [ln for ln in csv.read_text(encoding="utf-8").splitlines()
             if not ln.startswith("#")]
    meta = [f"# operator: {EVIL_OPERATOR}", f"# machine: {EVIL_MACHINE}",
            f"# notes: {EVIL_NOTES}", "# distance: relative"]
    evil_csv = root / "evil.csv"
    evil_csv.write_text("\n".join(meta) + "\n" + _evil_rows("\n".join(lines)),
                        encoding="utf-8")
    bare = root / "bare.h5"
    session_from_table(read_measurements(evil_csv), bare)
    full = root / "full.h5"
    session_from_table(read_measurements(evil_csv), full)
    # the demo's machine file under the name the table records (map refuses another machine's)
    machine = root / "machine.toml"
    machine.write_text(re.sub(r'(?m)^name = "[^"]*"', f'name = "{EVIL_MACHINE}"',
                              (demo1 / "machine.toml").read_text(encoding="utf-8"), count=1),
                       encoding="utf-8")
    for args in (("solve", full), ("map", full, "--machine", machine)):
        code, out = volmap(*args)
        assert code == 0, out
    s = read_session(full)
    assert s.metadata["operator"] == EVIL_OPERATOR and set(s.results) >= {"solve", "map"}
    assert EVIL_STATION in set(s.observations["station"])
    return bare, full


# -- the browser ----------------------------------------------------------------------------
LAYOUT_JS = (Path(__file__).parent / "report_layout_probe.js").read_text(encoding="utf-8")
"""The layout checks run in the page (tests/report_layout_probe.js): plotly's laid-out boxes."""

PROBE_HEAD = """<script>
window.__probe = {errors: []};
(function () {
  var orig = console.error;
  console.error = function () {
    window.__probe.errors.push(Array.prototype.join.call(arguments, " "));
    return orig.apply(console, arguments);
  };
  window.addEventListener("error", function (e) {
    var t = e.target || {};
    window.__probe.errors.push("error: " + (e.message || t.src || t.href || "resource"));
  }, true);
  window.addEventListener("unhandledrejection", function (e) {
    window.__probe.errors.push("rejection: " + e.reason);
  });
})();
</script>"""

PROBE_TAIL = r"""<script>
""" + LAYOUT_JS + r"""
window.volmapProbe = function () {
  var p = window.__probe;
  p.width = innerWidth;
  p.plots = document.querySelectorAll(".js-plotly-plot").length;
  p.divs = document.querySelectorAll(".plotly-graph-div").length;
  p.svg = document.querySelectorAll(".js-plotly-plot .main-svg").length;
  p.external = performance.getEntriesByType("resource").map(function (e) { return e.name; })
    .filter(function (n) { return !/^(file|data|blob|about):/.test(n); });
  p.body = document.body.innerText;
  p.alert_scripts = Array.prototype.filter.call(document.scripts, function (s) {
    return /alert\([134]\)/.test(s.textContent); }).length;
  p.injected = document.querySelectorAll("img[src='x'], b[onmouseover]").length;
  p.layout = volmapLayout();
  return JSON.stringify(p);
};
window.addEventListener("load", function () {
  setTimeout(function () {
    var out = document.createElement("pre");
    out.id = "volmap-probe";
    out.style.display = "none";
    out.textContent = volmapProbe();
    document.body.appendChild(out);
  }, 1000);
});
</script>"""
"""The probe, put before ``</body>``: ``volmapProbe()`` reads the page as drawn (the JSON of
what :func:`render` returns); 1 s after the load event its text is put in a hidden element
``volmap-probe``, which :class:`View` waits for."""

RECORD_FIGURES = """<script>(function () {
  var p, before = Object.getOwnPropertyDescriptor(window, "Plotly");
  window.__volmapFigures = [];
  Object.defineProperty(window, "Plotly", {configurable: true, get: function () { return p; },
    set: function (v) {
      p = v; if (before && before.set) before.set(v);
      if (!v || !v.newPlot || v.__volmapRecorded) return;
      var draw = v.newPlot;
      v.__volmapRecorded = true;
      v.__volmapDraw = draw;  // REDRAWN's, not recorded again
      v.newPlot = function (gd, data, layout, config) {
        window.__volmapFigures.push([gd, JSON.stringify(data), JSON.stringify(layout || {}),
                                     JSON.stringify(config || {})]);
        return draw.apply(this, arguments); }; }});
})();</script>"""
"""Put before the page's plotly.js (after GL_RATIO_1) when the page is to be read at other
widths: each ``Plotly.newPlot`` of the page, its figure kept (a JSON copy, before plotly
changes it) and drawn as the page draws it."""

PURGED = """window.__volmapFigures.map(function (f) {
  var gd = typeof f[0] === "string" ? document.getElementById(f[0]) : f[0];
  Plotly.purge(gd); return gd.id; }).length"""
"""Every plot of the page taken down (plotly's ``purge``: its drawing and its window resize
listener), before the viewport changes; the number of figures recorded."""

REDRAWN = """new Promise(function (done, fail) {
  if (innerWidth !== %d) { fail(new Error("the viewport is " + innerWidth + " px wide")); return; }
  Promise.all(window.__volmapFigures.map(function (f) {
    var gd = typeof f[0] === "string" ? document.getElementById(f[0]) : f[0];
    return Plotly.__volmapDraw(gd, JSON.parse(f[1]), JSON.parse(f[2]), JSON.parse(f[3]));
  }))
  .then(function () { setTimeout(function () { done(volmapProbe()); }, 1000); }, fail); })"""
"""After the viewport changed: every figure of the page drawn again from its own recorded
figure (``Plotly.newPlot``, as the page's scripts did at the load), then, 1 s later as after
the load, the probe read again. (Plotly's own relayout on a resize, ``Plots.resize``, ends
1-2 px apart from a load at that width in two of the demo report's plots at 1920 px: its
automatic margins start from the old width's; bench/render_resize.py.)"""


GL_RATIO_1 = """<script>(function () { var p;
  Object.defineProperty(window, "Plotly", {configurable: true, get: function () { return p; },
    set: function (v) {
      p = v; if (v && v.setPlotConfig) v.setPlotConfig({plotGlPixelRatio: 1}); }});
})();</script>"""
"""Put before the page's plotly.js: its 3-D scenes drawn at 1 canvas pixel per CSS pixel, not
plotly's default 2 (bench/browser_cpu.py: ~20 % less CPU a full report; docs/testing.md).
Only the WebGL canvas's resolution changes: the laid-out boxes the probe checks are in CSS
pixels, and the scenes still need their WebGL context."""


class View:
    """A probe-instrumented page open in Chromium: loaded once, read at one width after
    another.

    Parameters
    ----------
    browser : Chromium
        The browser (tests/browser.py).
    probed : Path
        The probe-instrumented page (:func:`render`).
    width : int
        The viewport's width at the load (CSS px); its height is 3000 px.
    """

    def __init__(self, browser, probed: Path, width: int) -> None:
        self.browser = browser
        self.tab = browser.open(probed.as_uri(), width, 3000)
        try:
            # the probe's output is hidden: the screenshot shows the page as without it
            self.probe_text = self.tab.wait_for_element("volmap-probe")
        except BaseException:
            self.tab.close()
            raise
        self.width = width
        self.figures = self.tab.evaluate("(window.__volmapFigures || []).length")
        drawn = json.loads(self.probe_text)
        self.drawn = {k: drawn[k] for k in ("plots", "divs", "svg")}
        """What the load drew (plots, their divs and SVG layers): every redraw draws as much."""

    def at(self, width: int) -> dict:
        """The probe's findings at viewport ``width``: the viewport set to it
        (``Emulation.setDeviceMetricsOverride``, as at the load) and every plot laid out
        drawn again from its recorded figures (PURGED, REDRAWN) if the page was at another
        width. The page drawn again reads as the page loaded at that width
        (bench/render_resize.py: every probe field and every plot element's box the same,
        docs/testing.md)."""
        if width != self.width:
            self.width = None  # until it is read at the new width
            assert self.figures, "no figure recorded to draw again (RECORD_FIGURES)"
            purged = self.tab.evaluate(PURGED)
            assert purged == self.figures, (purged, self.figures)
            self.tab.call("Emulation.setDeviceMetricsOverride",
                          {"width": width, "height": 3000, "deviceScaleFactor": 1,
                           "mobile": False})
            self.probe_text = self.tab.evaluate(REDRAWN % width)
            self.width = width
        probe = json.loads(self.probe_text)
        assert probe["width"] == width, (probe["width"], width)
        assert {k: probe[k] for k in self.drawn} == self.drawn, "not every plot drawn again"
        return probe

    def close(self) -> None:
        self.tab.close()


SHARED: dict[str, View] = {}
"""The pages kept open for the tests that follow (``render(..., share=True)``), by the
SHA-256 of the probe-instrumented page: one load per page and browser, SHARED_MAX kept;
closed after the last test of the xdist group whose test loaded them (tests/conftest.py)."""
SHARED_MAX = 2


def close_shared() -> None:
    """Close the pages in :data:`SHARED` (tests/conftest.py, after a group's last test)."""
    while SHARED:
        view = SHARED.pop(next(iter(SHARED)))
        if view.browser.alive:
            view.close()


def _shared_view(views: dict[str, View], browser, probed_text: str, probed: Path,
                 width: int) -> View:
    """The open view of ``probed_text`` in ``browser`` from ``views``, loaded now (and kept
    there) if there is none."""
    key = hashlib.sha256(probed_text.encode("utf-8")).hexdigest()
    view = views.get(key)
    if view is not None and view.browser is browser and browser.alive:
        return view
    for old in [k for k, v in views.items() if v.browser is not browser or not v.browser.alive]:
        del views[old]  # its browser is gone (the fixture started another)
    while len(views) >= SHARED_MAX:  # the oldest closed
        views.pop(next(iter(views))).close()
    probed.write_text(probed_text, encoding="utf-8")
    views[key] = view = View(browser, probed, width)
    return view


PAGE_NAME = "page.html"
"""Every probe-instrumented page is loaded from this one file in the browser's own folder
(``Chromium.user_dir``), written anew for each load: V8 reuses a script it compiled
(plotly.js's 4.8 MB, and every function of it compiled since) only for the same source at
the same URL, line and column, in the same renderer process (tests/browser.py's
``--renderer-process-limit=1``) while the script it compiled lives (PLOTLY_HOLDER). The page
is still loaded whole, every script of it run; only the compiling is done once
(docs/testing.md, "Session 10 (browser)")."""
PLOTLY_LINE = 160
"""The line of the probe-instrumented page (0-based) where the embedded plotly.js starts:
the probe's scripts are followed by as many empty lines as put it there (_padding), so that
it starts at the same line and column in every page (volmap's pages: after
``<script type="text/javascript">`` at the start of a line)."""
PLOTLY_HOLDER = "</script></head><body></body></html>"
"""The end of the page that holds the compiled plotly.js open in each browser: the start of
the first page rendered in it, up to its plotly.js, then this (_hold_plotly)."""


def _plotly_bundle() -> str:
    """The plotly.js volmap's pages embed (``reports/html.py``), read once."""
    global _BUNDLE
    if _BUNDLE is None:
        import plotly.offline

        _BUNDLE = plotly.offline.get_plotlyjs()
    return _BUNDLE


_BUNDLE: str | None = None


def _padding(text: str, head: str) -> str:
    """The empty lines that put ``text``'s plotly.js at line PLOTLY_LINE once ``head`` is put
    after its ``<head>`` ("" for a page without it, or whose plotly.js starts further down)."""
    at = text.find(_plotly_bundle())
    if at < 0 or text.find("<head>") > at:
        return ""
    return "\n" * max(0, PLOTLY_LINE - text.count("\n", 0, at) - head.count("\n"))


def _hold_plotly(browser, probed: Path, probed_text: str) -> None:
    """Once per browser: a page at ``probed``'s URL holding only ``probed_text``'s start up
    to the end of its plotly.js (PLOTLY_HOLDER), loaded and kept open, so that V8 keeps the
    plotly.js it compiled (with the functions compiled since) for every later page's."""
    if browser.plotly_holder is not None:
        return
    bundle = _plotly_bundle()
    at = probed_text.find(bundle)
    if at < 0 or probed_text.count("\n", 0, at) != PLOTLY_LINE:
        return
    probed.write_text(probed_text[:at + len(bundle)] + PLOTLY_HOLDER, encoding="utf-8")
    browser.plotly_holder = browser.open(probed.as_uri(), 1400, 3000)


def render(chromium, page: Path, tmp: Path, screenshot: str | None = None,
           width: int = 1400, pdf: Path | None = None, own_gl_ratio: bool = False,
           share: bool | dict[str, View] = False) -> dict:
    """Load ``page`` (a probe-instrumented copy of it) in Chromium (``chromium``: the fixture of
    tests/conftest.py), in a viewport ``width`` × 3000 px; the probe's findings (``layout``:
    tests/report_layout_probe.js) and ``console``: the console errors and uncaught exceptions
    the browser reported (tests/browser.py) since the page was loaded. With ``pdf``, the page
    printed to that PDF file once drawn (the browser's print to PDF). The 3-D scenes at the
    page's own pixel ratio with ``own_gl_ratio`` or ``pdf`` (the printed stills are the
    page's), else at 1 (GL_RATIO_1). With ``share`` (not with ``pdf``) the page stays open in
    :data:`SHARED` (or in the dict ``share``, whose views the caller closes), by its text's
    SHA-256: a later render of the same page reads it on the page already loaded, at its own
    width (:meth:`View.at`: the figures drawn again at that width)."""
    text = page.read_text(encoding="utf-8")
    head = PROBE_HEAD if own_gl_ratio or pdf is not None else PROBE_HEAD + GL_RATIO_1
    views = None if pdf is not None or share is False else SHARED if share is True else share
    if views is not None:
        head += RECORD_FIGURES
    probed_text = (text.replace("<head>", "<head>" + head + _padding(text, head), 1)
                   .replace("</body>", PROBE_TAIL + "</body>", 1))
    # every test calls the browser after all its other assertions: VOLMAP_NO_CHROMIUM skips
    # only the browser checks (tests/test_report_layout.py is browser-only)
    browser = chromium()
    probed = browser.user_dir / PAGE_NAME
    _hold_plotly(browser, probed, probed_text)
    if views is not None:
        view = _shared_view(views, browser, probed_text, probed, width)
    else:
        probed.write_text(probed_text, encoding="utf-8")
        view = View(browser, probed, width)
    tab = view.tab
    try:
        probe = view.at(width)
        shot = tmp / screenshot if screenshot else None
        if shot:
            tab.screenshot(shot)
        if pdf is not None:
            # printed once every 3-D scene has its print still (reports/html.py PRINT_STILLS)
            probe["scenes_3d"] = tab.evaluate(STILLS_DRAWN)
            pdf.write_bytes(tab.print_pdf())
        tab.evaluate("0")  # a round trip: the console events sent before it have arrived
        probe["console"] = list(tab.console)
    finally:
        if views is None:
            view.close()
    if shot:
        assert shot.stat().st_size > 10_000
        ARTIFACTS.mkdir(exist_ok=True)
        shutil.copy(shot, ARTIFACTS / screenshot)
    return probe


STILLS_DRAWN = """new Promise(function (done) { (function look() {
  var want = 0, have = document.querySelectorAll("img.print-still[src^='data:image/png']").length;
  document.querySelectorAll(".plotly-graph-div").forEach(function (gd) {
    var s = gd._fullLayout && gd._fullLayout._subplots; want += s && s.gl3d ? s.gl3d.length : 0;
  });
  if (have >= want) done(want); else setTimeout(look, 20); })(); })"""
"""The number of 3-D scenes in the page, once each has its print still (polled every 20 ms)."""


def printed_colours(pdf: Path) -> list[list[int]]:
    """For each page of ``pdf``, the number of distinct byte values in each image drawn on it
    (its decoded samples, PDF 32000-1 8.9.5): a canvas printed blank is one colour, 1."""
    import pypdf

    def images(xobjects) -> list[int]:
        found = []
        for ref in (xobjects or {}).values():
            obj = ref.get_object()
            if obj.get("/Subtype") == "/Image":
                found.append(len(np.unique(np.frombuffer(obj.get_data(), np.uint8))))
            elif obj.get("/Subtype") == "/Form":
                found += images((obj.get("/Resources") or {}).get("/XObject"))
        return found

    return [images((p.get("/Resources") or {}).get("/XObject"))
            for p in pypdf.PdfReader(pdf).pages]


def assert_clean(probe: dict, plots: int) -> None:
    assert probe["errors"] == [], probe["errors"]
    assert probe["console"] == [], probe["console"]
    assert probe["external"] == [], probe["external"]
    assert probe["divs"] == plots
    assert probe["plots"] == plots
    assert probe["svg"] >= plots
    assert_layout(probe)


def assert_layout(probe: dict) -> None:
    """No empty table cell or header; in no plot a legend over a colour bar or the title, a
    label over a label, anything outside the plot or cut by a 3D scene, two legend entries in
    one colour (tests/report_layout_probe.js), nor an HTML entity in text a reader sees."""
    layout = probe["layout"]
    assert layout["empty_cells"] == [], layout["empty_cells"][:10]
    problems = {p["title"]: p["problems"] for p in layout["plots"] if p["problems"]}
    assert problems == {}, problems
    shown = {p["title"]: ENTITY.findall(p["text"]) for p in layout["plots"]}
    assert {k: v for k, v in shown.items() if v} == {}, "escaped twice"
    assert not ENTITY.search(probe["body"]), ENTITY.search(probe["body"]).group(0)


EXTERNAL = re.compile(r"""(?:src|href)\s*=\s*["']?\s*(?:https?:|//)|url\(\s*["']?\s*(?:https?:|//)
                      |<link\b|@import""", re.I | re.X)


def outside_plotly(text: str) -> str:
    """The page without the embedded plotly.js bundle (which holds URLs in its own code)."""
    import plotly.offline

    bundle = plotly.offline.get_plotlyjs()
    assert text.count(bundle) == 1, "plotly.js must be embedded exactly once"
    return text.replace(bundle, "")


SIGN_DEFINITION = re.compile(r"\b(correction|deviation|error)\s*=\s*([^<.;,]{0,100})", re.I)
"""A sentence defining a signed quantity: "Correction = …", "error = actual − nominal"."""


def assert_sign_words(page: str) -> None:
    """Every definition of a correction, deviation or error on the page (text, plot titles and
    hover texts alike) has DESIGN.md's sign: error = deviation = actual/adjusted − nominal,
    correction = −error. Review finding 7 (session 4): the point-deviation section said
    "Correction = adjusted − nominal"."""
    found = [(m.group(1).lower(), " ".join(m.group(2).split()))
             for m in SIGN_DEFINITION.finditer(html.unescape(page))]
    assert ("deviation", "adjusted − nominal reflector position (the correction is its "
            "negative") in found, found
    for word, rhs in found:
        if word == "correction":
            assert rhs.startswith(("−", "-")), (word, rhs)
        else:
            assert rhs.startswith(("actual", "adjusted", "measured")), (word, rhs)


PLOTLY_DIV_ID = re.compile(r"\b[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}\b")
"""The random id plotly gives each figure's ``<div>`` (a UUID)."""
MADE_ON = re.compile(r"(Made by volmap \S+ on )\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ")


def but_ids_and_time(text: str) -> str:
    """A report's text with plotly's random div ids numbered in their order of first
    appearance (each id's every use alike) and the time it was made left out: two reports of
    one session, made at different times, are then the same text."""
    ids: dict[str, int] = {}
    text = PLOTLY_DIV_ID.sub(lambda m: f"plot-{ids.setdefault(m.group(0), len(ids))}", text)
    return MADE_ON.sub(r"\1(time)", text)


# -- report ---------------------------------------------------------------------------------
DEMO1_REPORT = pytest.mark.xdist_group("demo1_report")
"""The renders of the demo's report.html (seed 1) in one test process, on one load of the page
(render's ``share``): this test's at 1400 px, tests/test_report_layout.py's at 1024 and 1920."""


@DEMO1_REPORT
def test_report_renders_every_part_in_chromium(chromium, demo1, tmp_path) -> None:
    code, out = volmap("report", str(demo1 / "session.h5"))
    assert code == 0, out
    page = demo1 / "session.report.html"
    assert page.is_file() and str(page) in out
    text = page.read_text(encoding="utf-8")
    rest = outside_plotly(text)
    assert not EXTERNAL.search(rest), EXTERNAL.search(rest).group(0)
    assert "<script src" not in text.lower()
    for part in ("volmap demo CMM (simulated)", "volmap demo", "volmap 0.1.0", "plan.toml",
                 "µm", "µrad", "EC0Y", "volumetric_max_um",
                 "interruption", "±2u"):
        assert part in text, part
    # whether the demo's noise flags a reading (|w| > 3.29: 0.1 % per reading) is chance
    assert "Flagged blunders" in text or "No observation flagged." in text
    assert "could not be shown" not in text
    assert "No error map" not in text and "No network solve" not in text
    # the demo machine is out of its 15 µm tolerance before compensation
    assert 'class="verdict fail"' in text
    assert_sign_words(rest)
    # overwriting an earlier report is fine; -o elsewhere
    code, _ = volmap("report", str(demo1 / "session.h5"), "-o", str(tmp_path / "r.html"))
    assert code == 0 and (tmp_path / "r.html").stat().st_size > 1_000_000
    code, _ = volmap("report", str(demo1 / "session.h5"))
    assert code == 0
    # the same page as the demo's own report.html (made by the same session_report), bar
    # plotly's random div ids and the time: the render is of that page, which
    # tests/test_report_layout.py renders at its widths on the same load
    assert but_ids_and_time(page.read_text(encoding="utf-8")) == but_ids_and_time(
        (demo1 / "report.html").read_text(encoding="utf-8"))
    # the browser last (VOLMAP_NO_CHROMIUM skips only this part)
    probe = render(chromium, demo1 / "report.html", tmp_path, "report.png", own_gl_ratio=True,
                   share=True)  # as readers see it
    assert_clean(probe, FULL_REPORT_PLOTS)
    assert "exaggeration" in probe["body"]


SUMMARY = re.compile(r"volmap export: (\w+) (positioning|cross) tables over (.+?) mm \(tool offset "
                     r"(.+?) mm\): volumetric error RMS ([\d.]+) um, max ([\d.]+) um; left by the "
                     r"tables: RMS ([\d.]+) um, max ([\d.]+) um")
ISG_SUMMARY = re.compile(r"volmap export: error list over (.+?) mm \(tool offset (.+?) mm\), "
                         r"as the kernel evaluates it .*?: volumetric error RMS ([\d.]+) um, "
                         r"max ([\d.]+) um; left by the tables: RMS ([\d.]+) um, max ([\d.]+) um")
RECHECK = re.compile(r"; as a re-check map shows it \(best-fit rigid motion removed\): RMS "
                     r"([\d.]+) \+- ([\d.]+) um, max ([\d.]+) \+- ([\d.]+) um \(U = 2u\)")


def compensation_rows(text: str) -> dict[str, list[str]]:
    """The rows of the report's "Compensation tables" section, by format (cells unescaped)."""
    return section_rows(text, "compensation")


def section_rows(text: str, section_id: str) -> dict[str, list[str]]:
    """The table rows of one report section, by their first cell (cells unescaped)."""
    section = re.search(rf'<section id="{section_id}".*?</section>', text, re.S)
    assert section, f"no {section_id} section"
    rows = {}
    for row in re.findall(r"<tr>(.*?)</tr>", section.group(0), re.S):
        cells = [html.unescape(c) for c in re.findall(r"<td[^>]*>(.*?)</td>", row, re.S)]
        if cells:
            rows[cells[0]] = cells
    return rows


def test_report_states_what_the_exported_tables_leave(demo1, tmp_path) -> None:
    """The report's predicted residual of the 1-D tables equals, cell for cell, what
    ``volmap export`` of the same session prints for each format (defaults: the demo's machine
    file's [compensation] states only LinuxCNC's backlash, 0). The report: the demo's own
    report.html (the session's ``volmap report`` page bar plotly's div ids and the time:
    test_report_renders_every_part_in_chromium)."""
    text = (demo1 / "report.html").read_text(encoding="utf-8")
    rows = compensation_rows(text)
    section = re.search(r'<section id="compensation".*?</section>', text, re.S).group(0)
    in_full = {html.unescape(li) for li in re.findall(r"<li>(.*?)</li>", section, re.S)}
    assert sorted(rows) == ["fanuc", "heidenhain", "isg", "linuxcnc", "sinumerik"]
    # ISG (review 3, finding 12): what its error list leaves as the kernel evaluates it, and
    # its assumed sign with the opposite sign's figure, as volmap export prints them
    isg = rows.pop("isg")
    code, out = volmap("export", str(demo1 / "session.h5"), "--format", "isg", "-o",
                       str(tmp_path / "isg"))
    assert code == 0, out
    ((volume, tool, *numbers),) = ISG_SUMMARY.findall(out)
    assert isg[1:4] == ["volumetric error list (GRID), hold", tool, volume], isg
    assert isg[4:8] == numbers and isg[8:10] == ["—", "—"], (isg, numbers)
    (warned,) = re.findall(r"^volmap export: warning: (.*)$", out, re.M)
    opposite = re.search(r"with the opposite sign these tables would leave RMS ([\d.]+) µm, "
                         r"max ([\d.]+) µm", warned).groups()
    assert isg[10] == ("sign assumed (docs/export-grid-isg.md): confirm with the one-node test "
                       f"(with the opposite sign they would leave RMS {opposite[0]}, max "
                       f"{opposite[1]} µm)"), isg[10]
    assert float(opposite[1]) > 1.9 * float(numbers[1])  # about twice the error
    assert f"isg: {warned}" in in_full
    assert "ISG: sign assumed" in " ".join(html.unescape(section).split())
    for fmt_name, cells in rows.items():
        assert len(cells) == 11 and all(c.strip() and c != "—" for c in cells), cells
        code, out = volmap("export", str(demo1 / "session.h5"), "--format", fmt_name, "-o",
                           str(tmp_path / fmt_name))
        assert code == 0, out
        (found,) = SUMMARY.findall(out)
        method, structure, volume, tool, *numbers = found
        assert cells[1].startswith(f"{method} {structure.replace('cross', 'positioning + cross')}"
                                   ", hold"), cells
        assert cells[2] == tool and cells[3] == volume
        assert cells[4:8] == numbers, (fmt_name, cells, numbers)
        assert float(numbers[2]) < float(numbers[0])  # the tables leave less than there was
        # as a re-check map shows it, ± U (review 2, finding 25): the export's figures
        (again,) = RECHECK.findall(out)
        assert cells[8:10] == [f"{again[0]} ± {again[1]}", f"{again[2]} ± {again[3]}"], cells
        # the export's warnings: the gist in the row, in full below the table
        warned = re.findall(r"^volmap export: warning: (.*)$", out, re.M)
        assert len(cells[10].split("; ")) == len(warned), (cells[10], warned)
        for w in warned:
            assert f"{fmt_name}: {w}" in in_full, w
        # the demo's reference position 0, 0, 0 lies outside its measured range on every axis
        assert cells[10].startswith("the map's reference position lies outside the measured "
                                    "range: X 0 (measured 150..1350), Y 0 (measured 120..1080), "
                                    "Z 0 (measured -900..-100) mm") or fmt_name == "linuxcnc", \
            cells[10]
        if fmt_name == "linuxcnc":  # the trims at home, per axis in µm, and what to do
            (trims,) = re.findall(r"trim at the home position \(X 0, Y 0, Z 0 mm\) is "
                                  r"X (\S+) µm, Y (\S+) µm, Z (\S+) µm", out)
            assert cells[10].startswith(f"trim at home (X 0, Y 0, Z 0 mm): X {trims[0]}, Y "
                                        f"{trims[1]}, Z {trims[2]} µm, above 1 µm: move each "
                                        "joint once after homing"), cells[10]
    assert rows["linuxcnc"][1] == "lsq positioning, hold, trivkins"
    # the 3-D-capable cross tables leave less than the positioning tables alone
    assert float(rows["sinumerik"][6]) < float(rows["linuxcnc"][6])

    # a session whose machine file has a [compensation] table: its options, in both
    import h5py

    session = tmp_path / "with-options.h5"
    shutil.copy(demo1 / "session.h5", session)
    with h5py.File(session, "r+") as f:
        text = f["machine/toml"].asstr()[()]
        del f["machine/toml"]
        assert "[compensation.linuxcnc]\n" in text  # the demo's: its backlash (0)
        f["machine"].create_dataset("toml", dtype=h5py.string_dtype(), data=text.replace(
            "[compensation.linuxcnc]\n", "[compensation.linuxcnc]\nkinematics = \"volmapkins\"\n")
            + "\n[compensation]\ntool_offset = [0.0, 0.0, -120.0]\n"
            "volume = { X = [300.0, 1100.0] }\n")
    code, out = volmap("report", str(session), "-o", str(tmp_path / "o.html"))
    assert code == 0, out
    text = (tmp_path / "o.html").read_text(encoding="utf-8")
    assert "with the options of the session&#x27;s machine file, [compensation]" in text
    rows = compensation_rows(text)
    for fmt_name in ("linuxcnc", "sinumerik"):
        code, out = volmap("export", str(session), "--format", fmt_name, "-o",
                           str(tmp_path / f"o-{fmt_name}"))
        assert code == 0, out
        (found,) = SUMMARY.findall(out)
        cells = rows[fmt_name]
        assert cells[2] == found[3] == "0, 0, -120"
        assert cells[3] == found[2] and found[2].startswith("X 300..1100, ")
        assert cells[4:8] == list(found[4:]), (fmt_name, cells, found)
    assert rows["linuxcnc"][1] == "lsq positioning, hold, volmapkins"


def test_report_escapes_user_text(chromium, evil_sessions, tmp_path) -> None:
    """Markup in every user text — the session's names, and the report's identification
    (--set) that reaches the printed pages' CSS margin boxes — is shown as text, on screen
    and on every page of the browser's print to PDF (reports/identification.py)."""
    import pypdf

    _bare, full = evil_sessions
    page = tmp_path / "evil.html"
    code, out = volmap("report", str(full), "-o", str(page), "--set",
                       f"report_id={EVIL_REPORT_ID}", "--set", f"customer={EVIL_CUSTOMER}")
    assert code == 0, out
    text = page.read_text(encoding="utf-8")
    for raw in (EVIL_OPERATOR, "<img src=x", "<b onmouseover", "alert(1)</script>",
                "alert(5)</script>", "</style><script>"):
        assert raw not in text, raw
    assert html.escape(EVIL_OPERATOR) in text
    assert html.escape(EVIL_MACHINE) in text
    pdf = tmp_path / "evil.pdf"
    probe = render(chromium, page, tmp_path, pdf=pdf)
    assert_clean(probe, FULL_REPORT_PLOTS)  # no entity left in any text a reader sees
    assert probe["alert_scripts"] == 0 and probe["injected"] == 0
    for raw in (EVIL_OPERATOR, EVIL_MACHINE, EVIL_NOTES, EVIL_STATION, EVIL_REPORT_ID,
                EVIL_CUSTOMER):
        assert raw in probe["body"], raw  # shown as text
    plots = {p["title"].split(" (")[0].split(":")[0]: p for p in probe["layout"]["plots"]}
    # the station's label in the 3D setup plot, and a residual's hover text, literally
    assert EVIL_STATION in plots["Setup"]["labels"], plots["Setup"]["labels"]
    assert f"{EVIL_STATION} → {EVIL_POINT} (distance)" in plots["Normalized residuals"][
        "hover"], plots["Normalized residuals"]["hover"]
    # printed: the identification, literally, and "page i of n" at the head of every page
    # (ISO/IEC 17025 7.8.2.1 d); the last page says where the report ends
    pages = [p.extract_text() for p in pypdf.PdfReader(pdf).pages]
    assert len(pages) >= 5, len(pages)
    for i, page_text in enumerate(pages, start=1):
        head = page_text.splitlines()[0]
        # no laboratory fields given: every page is marked a draft (review 3, finding 17)
        assert head == f"DRAFT, Report {EVIL_REPORT_ID} page {i} of {len(pages)}", (i, head)
    assert f"End of report {EVIL_REPORT_ID}." in pages[-1]
    # the 3-D scenes print (WebGL canvases print as one colour: their stills stand in)
    assert probe["scenes_3d"] == 2
    colours = printed_colours(pdf)
    for title in ("Setup: tracker stations", "Error vectors at the measured points"):
        on = [i for i, t in enumerate(pages) if title in t]
        assert len(on) == 1, (title, on)
        assert max(colours[on[0]], default=0) > 16, (title, colours[on[0]])


def test_report_says_what_is_missing(chromium, evil_sessions, tmp_path) -> None:
    bare, _ = evil_sessions
    page = tmp_path / "bare.html"
    code, out = volmap("report", str(bare), "-o", str(page))
    assert code == 0, out
    text = page.read_text(encoding="utf-8")
    assert "No network solve" in text and "No error map" in text
    assert "could not be shown" not in text
    assert html.escape(EVIL_OPERATOR) in text and EVIL_OPERATOR not in text
    probe = render(chromium, page, tmp_path)
    assert_clean(probe, 3)  # setup (planned points), air data, events


def with_tolerances(session: Path, dst: Path, lines: str) -> Path:
    """A copy of ``session`` whose stored machine file has ``[tolerances]`` = ``lines``."""
    import h5py

    shutil.copyfile(session, dst)
    with h5py.File(dst, "r+") as f:
        text = f["machine/toml"][()].decode()
        text = re.sub(r"(?m)^\[tolerances\][^[]*", "[tolerances]\n" + lines + "\n", text)
        del f["machine/toml"]
        f["machine"].create_dataset("toml", data=text, dtype=h5py.string_dtype())
    return dst


def test_report_judges_component_ranges_in_the_measured_region(demo2, tmp_path) -> None:
    """Finding 14: demo seed 2's EAX ranges 20.87 µrad over the travel (150 mm extrapolated at
    each end of X) and 16.68 µrad over the measured X 150..1350 mm (the simulator's truth
    there: 16.80). Against 17.5 µrad the report's verdict is the measured region's (pass),
    with the value of a dense evaluation of the map there, and says the travel's figure is
    not judged."""
    from reports.data import load_map, measured_region

    session = with_tolerances(demo2 / "session.h5", tmp_path / "s.h5",
                              "volumetric_max_um = 40.0\nEAX_urad = 17.5")
    page = tmp_path / "r.html"
    code, out = volmap("report", str(session), "-o", str(page))
    assert code == 0, out
    text = page.read_text(encoding="utf-8")
    src = load_map(session)
    lo, hi = measured_region(src.model, src.data)["X"]
    v = src.model.component("EAX", np.linspace(lo, hi, 20001))[0] * 1e6
    row = section_rows(text, "verdict")["EAX"]
    assert float(row[2]) == pytest.approx(v.max() - v.min(), abs=0.01), row
    assert "measured part of the travel (X 150..1350 mm" in row[1], row
    assert row[-1] == "pass: conformance proven", row
    assert re.search(r'class="verdict pass">PASS<', text)
    assert "non-conformance proven" not in outside_plotly(text)


def with_map_claims(session: Path, dst: Path, not_determined: dict[str, str]) -> Path:
    """A copy of ``session`` whose stored map (model.json) declares ``not_determined``."""
    import h5py

    shutil.copyfile(session, dst)
    with h5py.File(dst, "r+") as f:
        g = f["results/map"]
        data = json.loads(g["model_json"][()].decode())
        data["not_determined"] = not_determined
        del g["model_json"]
        g.create_dataset("model_json", data=json.dumps(data), dtype=h5py.string_dtype())
    return dst


def test_report_shows_what_the_map_did_not_determine_and_where_it_extrapolates(
        chromium, demo2, tmp_path) -> None:
    """Finding 13: the map's not_determined list (component and reason) is in the ISO 230-1
    components section, marked in the squareness table and beside the verdict; every component
    plot shades the travel outside the measured range (demo: X 150..1350 of 0..1500 mm, Y
    120..1080 of 0..1200, Z -900..-100 of -1000..0); the page renders clean in Chromium."""
    why = {"EAX": "u 18.1 µm exceeds the largest measured error 10.5 µm",
           "EB0Z": "u 16.5 µm exceeds the largest measured error 10.5 µm"}
    session = with_map_claims(demo2 / "session.h5", tmp_path / "s.h5", why)
    page = tmp_path / "r.html"
    code, out = volmap("report", str(session), "-o", str(page))
    assert code == 0, out
    text = page.read_text(encoding="utf-8")
    rows = section_rows(text, "components")
    assert {k: rows[k][1] for k in why} == why, rows
    assert "EB0Z (not determined)" in section_rows(text, "squareness"), text
    verdict = re.search(r'<section id="verdict".*?</section>', text, re.S).group(0)
    assert "Not determined by these data (why: ISO 230-1 components): EAX, EB0Z." in verdict
    components = re.search(r'<section id="components".*?</section>', text, re.S).group(0)
    assert "Grey: outside the measured part of the axis (X 150..1350 mm, Y 120..1080 mm, " \
        "Z -900..-100 mm)" in components
    figures = components.split("Plotly.newPlot(")[1:]
    assert len(figures) == 3
    for fig, (lo, hi), travel in zip(figures, ((150, 1350), (120, 1080), (-900, -100)),
                                     ((0, 1500), (0, 1200), (-1000, 0)), strict=True):
        rects = {(float(a), float(b)) for a, b in
                 re.findall(r'"type":"rect","x0":([-\d.e]+),"x1":([-\d.e]+)', fig)}
        assert rects == {(travel[0], lo), (hi, travel[1])}, rects
        assert fig.count('"type":"rect"') == 12  # both ends of all six components
    assert json.dumps("EAX / µrad (not determined)").replace("/", "\\u002f") in figures[0]
    assert_clean(render(chromium, page, tmp_path), FULL_REPORT_PLOTS)


def test_a_map_without_a_solve_states_what_is_missing_and_never_nan(demo2, tmp_path) -> None:
    """Finding 9: a session mapped (volmap map adjusts the network itself) but never solved:
    the offsets come from the observations (not "up to nan mm"), the residuals section gives
    the map's own σ0 and χ² test and says the residuals are not stored, and the verdict says
    it rests on a map without a stored solve."""
    import h5py

    from app.session import read_session

    session = tmp_path / "s.h5"
    shutil.copyfile(demo2 / "session.h5", session)
    with h5py.File(session, "r+") as f:
        del f["results/solve"]
    page = tmp_path / "r.html"
    code, out = volmap("report", str(session), "-o", str(page))
    assert code == 0, out
    text = page.read_text(encoding="utf-8")
    shown = html.unescape(re.sub(r"<[^>]+>", " ", outside_plotly(text)))
    assert not re.search(r"\bnan\b", shown, re.I)
    obs = read_session(session).observations
    longest = np.linalg.norm(obs[["tx", "ty", "tz"]].to_numpy(float), axis=1).max()
    assert f"offsets up to {longest:.0f} mm" in shown and longest > 50
    sigma0 = json.loads((demo2 / "map" / "summary.json").read_text())["adjustment"]["sigma0"]
    residuals = re.search(r'<section id="residuals".*?</section>', text, re.S).group(0)
    assert f"(volmap map): σ0 = {sigma0:.3f}, global χ² test passed; its residuals and " \
        "flagged readings are not stored" in html.unescape(residuals), residuals
    header = re.search(r"<header>.*?</header>", text, re.S).group(0)
    assert "Based on a map whose network residuals are not in this session (no volmap " \
        "solve)." in header


def test_report_names_the_machine_state_it_judges(demo1, demo2, evil_sessions,
                                                   tmp_path) -> None:
    """Finding 16: the verdict is on the machine as measured, compensation on or off as the
    session records it (volmap run --compensation; the demo records "off": its simulator
    applies none), and never "before compensation" when nothing says so."""
    import h5py

    from app.session import read_session

    assert read_session(demo1 / "session.h5").metadata["compensation"] == "off"
    on = tmp_path / "on.h5"
    shutil.copyfile(demo2 / "session.h5", on)
    with h5py.File(on, "r+") as f:
        f["metadata"].attrs["compensation"] = "on"
    _, full = evil_sessions
    said = {}
    for name, session in (("off", demo1 / "session.h5"), ("on", on), ("unknown", full)):
        page = tmp_path / f"{name}.html"
        code, out = volmap("report", str(session), "-o", str(page))
        assert code == 0, out
        header = re.search(r"<header>.*?</header>", page.read_text(encoding="utf-8"), re.S)
        said[name] = html.unescape(re.sub(r"<[^>]+>", " ", header.group(0)))
    assert "Verdict on the machine as measured, with the controller's compensation off " \
        "(recorded at the run): the machine before compensation; the machine at 20 °C (ISO " \
        "1): corrected from scales at 20.00 °C ± 0.021 K with expansion 11.5 ppm/K" \
        in said["off"], said["off"]  # the demo records the simulator's temperature (finding 2)
    assert "compensation active (recorded at the run): a re-check of the compensated " \
        "machine" in said["on"] and "before compensation" not in said["on"]
    assert "with whatever compensation the controller had active (not recorded: volmap run " \
        "--compensation on|off)" in said["unknown"] and "before compensation" not in \
        said["unknown"]


def test_report_refuses_bad_input(tmp_path) -> None:
    code, out = volmap("report", str(tmp_path / "nope.h5"))
    assert code == 2 and "not found" in out
    junk = tmp_path / "junk.h5"
    junk.write_text("not a session", encoding="utf-8")
    code, out = volmap("report", str(junk))
    assert code == 2 and "junk.h5" in out
    assert not (tmp_path / "junk.report.html").exists()


# -- compare --------------------------------------------------------------------------------
def _inject(src: Path, dst: Path, name: str, delta: float) -> Path:
    data = json.loads(src.read_text(encoding="utf-8"))
    hits = [p for p in data["parameters"] if p["name"] == name]
    assert len(hits) == 1
    hits[0]["value"] += delta
    dst.write_text(json.dumps(data), encoding="utf-8")
    return dst


def test_compare_names_an_injected_squareness_change(chromium, demo1, demo2, tmp_path) -> None:
    model = demo1 / "map" / "model.json"
    changed = _inject(model, tmp_path / "changed.json", "EC0Y", 20e-6)
    code, out = volmap("compare", str(model), str(changed), "--json")
    assert code == 1, out
    result = json.loads(out)
    assert result["verdict"] == "changed: worse" and result["changed"] == ["EC0Y"]
    assert result["worse"] == ["EC0Y"] and result["alpha"] == 0.01
    assert result["squareness"]["EC0Y"]["change"] == pytest.approx(20.0, abs=1e-6)
    # the other way round it is an improvement: said so, exit 0
    code, out = volmap("compare", str(changed), str(model))
    assert code == 0 and "changed: improved (EC0Y smaller)" in out, out
    # against a re-measurement with new noise: EC0Y is named
    page = tmp_path / "compare.html"
    code, out = volmap("compare", str(demo2 / "session.h5"), str(changed), "--json", "-o",
                       str(page))
    assert code == 1, out
    assert "EC0Y" in json.loads(out)["changed"]
    text = page.read_text(encoding="utf-8")
    assert not EXTERNAL.search(outside_plotly(text))
    probe = render(chromium, page, tmp_path, "compare-changed.png")
    assert_clean(probe, 2)
    assert "CHANGED: larger" in probe["body"] and "changed: worse" in probe["body"]


def in_time_order(*folders: Path) -> list[Path]:
    """The demo folders' sessions, earliest run first (the shared demos are made in the order
    the tests first ask for them)."""
    from app.session import read_session

    sessions = [f / "session.h5" for f in folders]
    return sorted(sessions, key=lambda s: read_session(s).metadata["started"])


def test_compare_refuses_one_map_twice_and_a_pair_out_of_time_order(chromium, demo1, demo2,
                                                                      tmp_path) -> None:
    """Review 2, finding 31. This test used to expect "unchanged" (χ² = 0) for the demo's
    session against its own model.json: that is one measurement, not two, and the test's
    u_comb = √2·u assumes two independent ones; it is now refused (exit 2, one line, nothing
    written), and so is a pair given later-first, whose "worse" and "improved" (and exit
    status) would be swapped, unless --order-as-given."""
    page = tmp_path / "same.html"
    for b in (demo1 / "map" / "model.json", demo1 / "session.h5"):
        code, out = volmap("compare", str(demo1 / "session.h5"), str(b), "-o", str(page))
        _one_line_refusal(code, out, f"{demo1 / 'session.h5'} and {b} are the same error map "
                          "(fingerprint ", "give maps of different runs")
        assert not page.exists()
    earlier, later = in_time_order(demo1, demo2)
    code, out = volmap("compare", str(later), str(earlier))
    _one_line_refusal(code, out, f"A ({later}, started ", f") was measured after B ({earlier}, "
                      "started ", "'worse' and 'improved' would be swapped", "--order-as-given")
    code, out = volmap("compare", str(later), str(earlier), "--order-as-given", "--json")
    assert code == 0, out
    assert json.loads(out)["order"].endswith(": compared as given (--order-as-given), B "
                                             "against A")
    # a re-measurement of the same machine (new noise, new dead paths; maps with the points'
    # full weight): unchanged. One fixed pair: at alpha = 1 % it could have been a false alarm
    # (tests/test_compare_rate.py measures the rate); it is not (global p = 0.33).
    code, out = volmap("compare", str(earlier), str(later), "--json", "-o", str(page))
    result = json.loads(out)
    assert code == 0 and result["verdict"] == "unchanged", out
    assert result["order"] == "" and result["changed"] == []
    assert result["global_test"]["dof"] == result["global_test"]["parameters"] > 40
    assert set(result["components"]) >= {"EXX", "EBZ", "ECY"}
    assert result["tolerances"] == {"volumetric_max_um": 15.0}
    # the browser last (VOLMAP_NO_CHROMIUM skips only this part)
    probe = render(chromium, page, tmp_path, "compare-unchanged.png")
    assert_clean(probe, 2)
    assert "unchanged" in probe["body"] and "false-alarm rate 1 %" in probe["body"]


def _one_line_refusal(code: int, out: str, *phrases: str) -> None:
    assert code == 2 and out.count("\n") == 1, out
    assert "Traceback" not in out
    for phrase in phrases:
        assert phrase in out, (phrase, out)


def test_compare_refuses_other_machines_and_models(demo1, evil_sessions, tmp_path) -> None:
    model = demo1 / "map" / "model.json"
    data = json.loads(model.read_text(encoding="utf-8"))
    other = tmp_path / "other.json"
    other.write_text(json.dumps(data | {"machine": "another CMM"}), encoding="utf-8")
    code, out = volmap("compare", str(model), str(other))
    _one_line_refusal(code, out, "different machines")
    travel = json.loads(json.dumps(data))
    travel["kinematics"]["travel"]["X"] = [0.0, 2000.0]
    moved = tmp_path / "travel.json"
    moved.write_text(json.dumps(travel), encoding="utf-8")
    code, out = volmap("compare", str(model), str(moved), "--json")
    _one_line_refusal(code, out, "incompatible", "travel")
    code, out = volmap("compare", str(model), str(tmp_path / "missing.json"))
    _one_line_refusal(code, out, "missing.json")
    garbage = tmp_path / "garbage.json"
    garbage.write_text("{", encoding="utf-8")
    code, out = volmap("compare", str(model), str(garbage))
    assert code == 2
    # an imported session of another machine (volmap map refuses another machine's file for
    # it: tests/test_harden_traceability.py)
    _bare, full = evil_sessions
    code, out = volmap("compare", str(demo1 / "session.h5"), str(full))
    _one_line_refusal(code, out, "full.h5", "different machines", "Evil CMM")
    # a session whose record of its machine differs from its map's (made before volmap map
    # refused that, or edited): compare still refuses it
    import h5py

    edited = tmp_path / "edited.h5"
    shutil.copyfile(full, edited)
    with h5py.File(edited, "r+") as f:
        f["metadata"].attrs["machine"] = "Other CMM"
    code, out = volmap("compare", str(demo1 / "session.h5"), str(edited))
    _one_line_refusal(code, out, "edited.h5", "measured 'Other CMM' but its error map was made")
    unnamed = _unnamed_import(demo1, tmp_path)
    code, out = volmap("compare", str(demo1 / "session.h5"), str(unnamed))
    _one_line_refusal(code, out, "does not record which machine")
    # --machine naming another machine
    machine = tmp_path / "machine.toml"
    machine.write_text((demo1 / "machine.toml").read_text(encoding="utf-8").replace(
        'name = "volmap demo CMM (simulated)"', 'name = "Bridge CMM 15-12-10"'),
        encoding="utf-8")
    code, out = volmap("compare", str(model), str(model), "--machine", str(machine))
    _one_line_refusal(code, out, "--machine names 'Bridge CMM 15-12-10'")


def _unnamed_import(demo1: Path, tmp_path: Path) -> Path:
    """The demo's readings imported without a '# machine:' line, with the demo's map."""
    from app.measurements import read_measurements
    from app.session import export_csv, read_session, session_from_table, write_results

    csv = tmp_path / "plain.csv"
    export_csv(demo1 / "session.h5", csv, overwrite=True)
    rows = [ln for ln in csv.read_text(encoding="utf-8").splitlines() if not ln.startswith("#")]
    csv.write_text("# distance: relative\n" + "\n".join(rows) + "\n", encoding="utf-8")
    out = tmp_path / "unnamed.h5"
    session_from_table(read_measurements(csv), out)
    r = read_session(demo1 / "session.h5").results["map"]
    write_results(out, "map", r.arrays, attrs={"summary_json": r.attrs["summary_json"]})
    return out


def test_compare_and_history_refuse_bad_numbers_and_never_overwrite(demo1, demo2,
                                                                    tmp_path) -> None:
    session = demo1 / "session.h5"
    model = demo1 / "map" / "model.json"
    data = json.loads(model.read_text(encoding="utf-8"))
    data["parameters"][3]["value"] = float("nan")
    nan = tmp_path / "nan.json"
    nan.write_text(json.dumps(data), encoding="utf-8")  # json writes NaN
    for args in (("compare", str(model), str(nan)),
                 ("history", str(model), str(nan), "-o", str(tmp_path / "h.html"))):
        code, out = volmap(*args)
        _one_line_refusal(code, out, "nan.json")
        # reports/data.py says "not a finite number"; app/errormap/io.py may refuse it first
        assert "not a finite number" in out or "NaN" in out, out
    assert not (tmp_path / "h.html").exists()
    for bad in ("nan", "0", "1", "inf", "-0.1"):
        code, out = volmap("compare", str(model), str(model), "--alpha", bad)
        # nan and inf are refused as numbers first (the cells' rule, app/cli/options.py)
        _one_line_refusal(code, out, "'--alpha'", "not a finite number" if bad in ("nan", "inf")
                          else "false-alarm rate")
    code, out = volmap("compare", str(model), str(model), "-k", "nan")
    _one_line_refusal(code, out, "--alpha")
    before = session.read_bytes()
    for args in (("compare", str(session), str(session), "-o", str(session)),
                 ("compare", str(session), str(session), "-o", str(session), "--force"),
                 ("history", str(session), "-o", str(session), "--force"),
                 ("history", str(model), str(session), "-o", str(model))):
        code, out = volmap(*args)
        _one_line_refusal(code, out, "input")
    assert session.read_bytes() == before
    existing = tmp_path / "existing.html"
    existing.write_text("keep me", encoding="utf-8")
    pair = [str(p) for p in in_time_order(demo1, demo2)]
    for cmd in (("compare", *pair), ("history", str(model))):
        code, out = volmap(*cmd, "-o", str(existing))
        _one_line_refusal(code, out, "exists", "--force")
        assert existing.read_text(encoding="utf-8") == "keep me"
        code, out = volmap(*cmd, "-o", str(existing), "--force")
        assert code == 0, out
        assert existing.stat().st_size > 1_000_000
        existing.write_text("keep me", encoding="utf-8")


# -- history --------------------------------------------------------------------------------
def test_history_trends_in_time_order(chromium, demo1, demo2, tmp_path) -> None:
    changed = _inject(demo1 / "map" / "model.json", tmp_path / "later.json", "EC0Y", 20e-6)
    page = tmp_path / "history.html"
    code, out = volmap("history", str(changed), str(demo2 / "session.h5"),
                       str(demo1 / "session.h5"), "-o", str(page), "--json")
    assert code == 0, out
    h = json.loads(out)
    times = [m["started"] for m in h["maps"]]
    assert times == sorted(times) and h["maps"][-1]["path"] == str(changed)
    assert h["maps"][-1]["squareness_urad"]["EC0Y"] == pytest.approx(
        h["maps"][0]["squareness_urad"]["EC0Y"] + 20.0, abs=5.0)
    assert set(h["maps"][0]["range"]) >= {"EXX", "ECZ"}
    assert h["tolerances"] == {"volumetric_max_um": 15.0}
    text = page.read_text(encoding="utf-8")
    assert not EXTERNAL.search(outside_plotly(text))
    assert "tolerance 15 " in text and "volumetric_max_um" in text
    # the measured region's max and RMS carry ±2u error bars, the u the verdict's function
    # gives (app.errormap.volumetric, recomputed here from each map)
    from app.compensation import load_map
    from app.errormap.volumetric import volumetric_with_u
    from reports.data import measured_region

    trend = text.split("Plotly.newPlot(")[1]
    bars = [json.loads("[" + a + "]") for a in
            re.findall(r'"error_y":\{"array":\[([^\]]*)\]', trend)]
    assert len(bars) == 2  # max and RMS of the region; the measured points' have none
    m, data = load_map(demo1 / "map" / "model.json")
    vol = volumetric_with_u(m, data["kinematics"].get("pitch") or {}, measured_region(m, data))
    by_time = [m_["path"] for m_ in h["maps"]].index(str(demo1 / "session.h5"))
    assert bars[0][by_time] == pytest.approx(2 * vol["u_max_um"], rel=1e-9)
    assert bars[1][by_time] == pytest.approx(2 * vol["u_rms_um"], rel=1e-9)
    other = tmp_path / "other.json"
    other.write_text(json.dumps(json.loads(changed.read_text()) | {"machine": "B"}),
                     encoding="utf-8")
    code, out = volmap("history", str(changed), str(other), "-o", str(tmp_path / "x.html"))
    assert code == 2 and "different machines" in out
    # the browser last (VOLMAP_NO_CHROMIUM skips only this part)
    probe = render(chromium, page, tmp_path, "history.png")
    assert_clean(probe, 4)
