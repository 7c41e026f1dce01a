"""The report's layout as a reader sees it, in headless Chromium at 1024, 1400 and 1920 px.

What tests/report_layout_probe.js reads from plotly's laid-out boxes (tests/test_report.py
``assert_layout``): no legend over a colour bar or a title, no label over a label, nothing cut
by a plot's edge or a 3D scene, no two legend entries in one colour, no empty table cell or
header, no HTML entity in text. Screenshots at each width go to tests/artifacts/ (look at
them: the checks catch overlap and clipping, not ugliness). A page is loaded once and read at
each width in turn (tests/test_report.py ``render``'s ``share``, ``View.at``: every figure drawn
again at the new width, which bench/render_resize.py found the same, probe and boxes, as a load
at that width).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import plotly.graph_objects as go
import pytest
from helpers_machines import VMC
from test_report import DEMO1_REPORT, WIDTHS, assert_layout, render, volmap

from reports import figures
from reports.html import figure_html, page


@pytest.fixture(scope="module")
def demo_report(demo_run) -> Path:
    """The shared ``volmap demo --seed 1``'s own report.html (tests/conftest.py; read-only):
    the page tests/test_report.py's test_report_renders_every_part_in_chromium renders (and
    proves the same as ``volmap report`` of the session's, bar plotly's div ids)."""
    return demo_run(1).out / "report.html"


@DEMO1_REPORT
@pytest.mark.parametrize("width", [w for w in WIDTHS if w != 1400])
def test_demo_report_layout_at_width(chromium, demo_report, tmp_path, width) -> None:
    """(1400 px: tests/test_report.py test_report_renders_every_part_in_chromium.) On the
    page that test loaded (its 3-D scenes at the page's own pixel ratio, as readers see it),
    every figure drawn again at this width (tests/test_report.py ``View.at``)."""
    probe = render(chromium, demo_report, tmp_path, f"report-{width}.png", width=width,
                   own_gl_ratio=True, share=True)
    assert probe["errors"] == [] and probe["console"] == []
    assert_layout(probe)
    plots = {p["title"].split(":")[0].split(" (")[0]: p for p in probe["layout"]["plots"]}
    # every station named in the setup plot (scene annotations, not hidden behind points)
    assert sorted(plots["Setup"]["labels"]) == ["S1", "S2", "S3", "S4", "S5"]
    # the volumetric plot: one legend for both of its plots (before, after, tolerance)
    assert plots["Volumetric error before and after the modelled compensation"][
        "legend_entries"] == 3


def test_vmc_setup_labels_apart_and_inside(chromium, tmp_path) -> None:
    """A machine tool's starter plan (volmap plan new): stations around a small table, some
    of them lined up under the camera. Every label shows, apart from the others, and no label
    or marker is cut by the scene."""
    from procedures.plan import load_plan

    machine = tmp_path / "vmc.toml"
    machine.write_text(VMC, encoding="utf-8")
    plan_path = tmp_path / "plan.toml"
    code, out = volmap("plan", "new", str(machine), "-o", str(plan_path))
    assert code == 0, out
    plan = load_plan(plan_path)
    stations = {s.id: np.array(s.position, float) for s in plan.stations}
    assert len(stations) == 5
    pts = plan.points()
    fig = figures.setup_3d(stations, np.array([p.nominal for p in pts]), [p.id for p in pts],
                           [p.offset for p in pts],
                           {p.offset: np.array(p.t) for p in pts})
    html_page = tmp_path / "vmc-setup.html"
    html_page.write_text(page("VMC setup", "<h1>VMC setup</h1>",
                              [("setup", "Setup", figure_html(fig))]), encoding="utf-8")
    views: dict = {}  # one load, the figure drawn again at each width (render's share)
    try:
        for width in WIDTHS:
            probe = render(chromium, html_page, tmp_path,
                           f"vmc-setup-{width}.png" if width == 1024 else None, width=width,
                           share=views)
            assert probe["errors"] == [] and probe["console"] == []
            assert_layout(probe)
            (setup,) = probe["layout"]["plots"]
            assert sorted(setup["labels"]) == sorted(stations), setup["labels"]
    finally:
        for view in views.values():
            view.close()


def test_station_labels_do_not_collide_on_screen() -> None:
    """The label placement itself (no browser): for stations stacked on one vertical line
    (same x, y: one screen point under a level camera, 40 mm apart in z) the labels are
    pushed apart by at least a label's size."""
    stations = np.array([[0.0, 0.0, -400.0], [0.0, 0.0, -440.0], [0.0, 0.0, -480.0],
                         [800.0, 500.0, -100.0]])
    points = np.array([[x, y, z] for x in (100, 700) for y in (100, 400) for z in (-100, -400)],
                      float)
    scene = figures._padded_scene(np.vstack([stations, points]))
    ann = figures.station_labels(stations, ["A", "B", "C", "D"], points, scene)
    s = figures._screen(stations, scene)
    scale = 450.0 / max(np.ptp(figures._screen(np.vstack([stations, points]), scene), axis=0))
    at = [(s[i] - s.mean(axis=0)) * scale * [1, 1] + [a["ax"], -a["ay"]]
          for i, a in enumerate(ann)]
    for i in range(len(at)):
        for j in range(i + 1, len(at)):
            dx, dy = np.abs(at[i] - at[j])
            assert dx >= 34 or dy >= 20, (ann[i]["text"], ann[j]["text"], dx, dy)


def test_trend_colours_distinct_for_nine_components() -> None:
    """The history's translational ranges: nine components in one plot, nine colours (EXX and
    EZZ were both blue with an eight-colour palette)."""
    names = ["EXX", "EYX", "EZX", "EXY", "EYY", "EZY", "EXZ", "EYZ", "EZZ"]
    fig = go.Figure(figures.trend(["2026-01-01", "2026-06-01"],
                                  {n: {"y": [1.0, 2.0]} for n in names}, "ranges", "µm", 10.0))
    colours = [t.line.color for t in fig.data if t.showlegend is not False]
    assert len(colours) == len(set(colours)) == len(names) + 1  # + the tolerance line


def test_volumetric_tolerance_over_the_max_bars_only() -> None:
    """The tolerance applies to the max: its line spans the "max" category (x = 0 ± 0.5) and
    stands in the histogram at x = tolerance; the legend names before, after, tolerance once."""
    s = {"before_max": 30.0, "before_rms": 12.0, "after_max": 4.0, "after_rms": 1.0}
    rng = np.random.default_rng(3)
    fig = go.Figure(figures.volumetric(s, rng.uniform(0, 30, 50), rng.uniform(0, 4, 50), 15.0))
    tol = [t for t in fig.data if t.legendgroup == "tolerance"]
    assert len(tol) == 2
    bar_line = next(t for t in tol if t.xaxis == "x")
    assert max(abs(x) for x in bar_line.x) < 0.5 and list(bar_line.y) == [15.0, 15.0]
    hist_line = next(t for t in tol if t.xaxis == "x2")
    assert list(hist_line.x) == [15.0, 15.0]
    assert [t.name for t in fig.data if t.showlegend is not False] == [
        "before compensation", "after compensation (modelled)", "tolerance on the max: 15 µm"]
    # the two histograms share their bins (side by side, not overlaid)
    hists = [t for t in fig.data if t.xaxis == "x2" and t.type == "bar"]
    assert len(hists) == 2 and list(hists[0].x) == list(hists[1].x)
    assert sum(hists[0].y) == 50 and sum(hists[1].y) == 50


def test_tables_have_no_empty_cells() -> None:
    from reports.html import table

    text = table(["a", "b"], [["x", ""], [None, "  "]])
    assert text.count("<td>—</td>") == 3 and "<td></td>" not in text


def test_flagged_readings_of_one_point_are_said_to_be_one_point() -> None:
    from reports.html import _flagged_points

    text = _flagged_points(["P2-03", "P2-03", "P1-01"], ["S1", "S5", "S2"])
    assert "3 flagged readings at 2 points." in text
    assert "P2-03: 2 readings (S1, S5)" in text and "P1-01:" not in text
    assert _flagged_points(["P1"], ["S1"]) == "<p>1 flagged reading at 1 point.</p>"


def test_residual_statistics_one_column_each() -> None:
    """RMS, max |v|, mean |v| and the signed mean in µm and in ppm: a column each, not
    crammed into one cell; the mean of the magnitudes is not called "mean" (review 2, finding
    28: read beside the RMS as a bias)."""
    from reports.html import _residuals_by_type

    text = _residuals_by_type({"counts": {"distance": 2}, "angles": None, "distance": {
        "n": 540, "rms_mm": 4e-4, "max_mm": 1.7e-3, "avg_mm": 2.9e-4, "mean_mm": 4e-7,
        "rms_ppm": 0.29, "max_ppm": 1.1, "avg_ppm": 0.22, "mean_ppm": 0.001}})
    heads = ["type", "n", "RMS / µm", "max |v| / µm", "mean |v| / µm", "mean / µm",
             "RMS / ppm", "max |v| / ppm", "mean |v| / ppm", "mean / ppm"]
    assert "".join(f"<th>{h}</th>" for h in heads) in text
    assert '<td class="num">0.400</td><td class="num">1.700</td>' in text
    assert "<br>" not in text
