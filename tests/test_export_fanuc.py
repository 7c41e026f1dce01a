"""FANUC export: PITCH.TXT and PARAMETERS.TXT read back by the control's rules.

The reader below is written from docs/export-fanuc.md (the FANUC parameter manuals), not from the
writer: a file framed by ``%`` lines; every block ``N<5 digits>P<signed integer>``, the N number
10000 + the compensation point number; per axis 3620 = R (point of the reference position),
3621 / 3622 the smallest / largest point, 3623 the magnification m, 3624 the interval I. Point n
holds the increment of the compensation over [ref + (n − R − 1)·I, ref + (n − R)·I]; the
compensation is 0 at the reference position, so at ref + k·I it is Σ points R+1 … R+k (k > 0) and
−Σ points R+k+1 … R (k ≤ 0), times detection unit × m. Bidirectional (3605#0 = 1): a second table
from point 3626 with the same sections for travel in the negative direction, whose compensation
at the reference position is 3627.

Truth: the simulator's ErrorModel; the correction is −(effective positioning error) relative to
the reference position (the work-chain sign applied: a work-chain axis moves the workpiece).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from drivers.sim.machine_model import ErrorModel
from reports.export.base import AXES, ExportError
from reports.export.fanuc import plan_fanuc, write_fanuc
from tests.test_export_linuxcnc import model_json  # noqa: F401  (the fixture)
from tests.test_export_sinumerik import TRAVEL, make_input

UNIT = 0.001  # mm, IS-B

_BLOCK = re.compile(r"^N(\d{5})P([+-]?\d+)$")


def read_pitch(path: Path) -> dict[int, int]:
    """{point number: value} of a pitch error compensation data file."""
    raw = path.read_bytes()
    assert b"\r" not in raw, "end of block is LF"
    lines = raw.decode("ascii").split("\n")
    assert lines[0] == "%" and lines[-2:] == ["%", ""], "framed by % lines, ends with LF"
    data: dict[int, int] = {}
    for number, line in enumerate(lines[1:-2], start=2):
        m = _BLOCK.match(line)
        assert m, f"line {number}: {line!r} is not an N…P… block"
        point = int(m.group(1)) - 10000
        assert 0 <= point and point not in data, f"line {number}: point {point}"
        data[point] = int(m.group(2))
    return data


def read_parameters(path: Path) -> dict[str, dict[str, str]]:
    """{axis: {parameter: value}} from the fixed-width table of PARAMETERS.TXT (8 characters
    for the parameter, 22 per axis column; the header row names the columns 'axis n (X)')."""
    lines = path.read_text(encoding="utf-8").splitlines()
    head = next(i for i, line in enumerate(lines) if line.startswith("param "))
    columns = [lines[head][8 + 22 * i: 30 + 22 * i].strip() for i in range(3)]
    axes = [re.match(r"axis \d+ \(([XYZ])\)", c).group(1) for c in columns]
    out: dict[str, dict[str, str]] = {a: {} for a in axes}
    for line in lines[head + 1:]:
        if not line.strip():
            break
        key = line[:8].strip()
        for i, a in enumerate(axes):
            out[a][key] = line[8 + 22 * i: 30 + 22 * i].strip()
    return out


def compensation_at_points(data: dict[int, int], p: dict[str, str], unit: float = UNIT,
                           first: str = "3621", absolute_at_ref: float = 0.0
                           ) -> tuple[np.ndarray, np.ndarray]:
    """(k, compensation mm at ref + k·I) for the points of one table, by the control's rule."""
    r, lo, hi = int(p["3620"]), int(p["3621"]), int(p["3622"])
    m = int(p["3623"])
    start = int(p[first])
    values = {n: data[start + (n - lo)] for n in range(lo, hi + 1)}
    ks, comp = [], []
    for k in range(lo - 1 - r, hi - r + 1):
        if k > 0:
            s = sum(values[n] for n in range(r + 1, r + k + 1))
        else:
            s = -sum(values[n] for n in range(r + k + 1, r + 1))
        ks.append(k)
        comp.append(absolute_at_ref + s * unit * m)
    return np.array(ks), np.array(comp)


def interval_mm(p: dict[str, str]) -> float:
    return float(p["3624"].split()[0])


def effective(model: ErrorModel, axis: str, q: np.ndarray) -> np.ndarray:
    sign = 1.0 if axis in model.tool_chain else -1.0
    return sign * model.component(f"E{axis}{axis}", q)


def check_roundtrip(model: ErrorModel, out: Path, travel=TRAVEL, ref=None) -> dict:
    data = read_pitch(out / "PITCH.TXT")
    params = read_parameters(out / "PARAMETERS.TXT")
    worst = {}
    for axis in AXES:
        p = params[axis]
        k, comp = compensation_at_points(data, p)
        r0 = 0.0 if ref is None else ref[axis]
        q = r0 + k * interval_mm(p)
        lo, hi = travel[axis]
        qc = np.clip(q, lo, hi)  # beyond the travel the edge value holds
        truth = -(effective(model, axis, qc) - effective(model, axis, np.array([r0]))[0])
        half = UNIT * int(p["3623"]) / 2
        worst[axis] = float(np.max(np.abs(comp - truth)))
        assert worst[axis] <= half + 1e-12, (axis, worst[axis])
        assert q[0] <= lo + 1e-9 and q[-1] >= hi - 1e-9, "the points cover the travel"
    return params


def test_default_machine_roundtrip_every_point_to_half_a_unit(tmp_path: Path) -> None:
    model = ErrorModel.default()
    written = write_fanuc(make_input(model), tmp_path, tables="lines")
    assert [p.name for p in written] == ["PITCH.TXT", "PARAMETERS.TXT"]
    params = check_roundtrip(model, tmp_path)
    # consecutive point ranges from 0, reference at machine 0: X 0 … 15 with R = 0
    assert params["X"]["3620"] == "0" and params["X"]["3621"] == "0"
    assert params["X"]["3622"] == "15" and params["Y"]["3621"] == "16"
    assert params["Z"]["3622"] == str(int(params["Z"]["3620"]))  # Z travels below ref only
    assert params["X"]["3605#0"] == "0" and params["X"]["3623"] == "1"
    assert params["X"]["3624"].startswith("100 mm (100000 u)")


def test_work_chain_axis_gets_the_opposite_sign(tmp_path: Path) -> None:
    base = ErrorModel.default()
    model = ErrorModel(("Z",), ("Y", "X"), dict(base.components), dict(base.squareness))
    write_fanuc(make_input(model), tmp_path, tables="lines")
    check_roundtrip(model, tmp_path)
    data = read_pitch(tmp_path / "PITCH.TXT")
    # EXX > 0 (scale 2 µm/m): the workpiece axis X moved too far, so its correction grows
    assert sum(data[n] for n in range(1, 16)) > 0


def test_large_error_raises_the_magnification_and_still_roundtrips(tmp_path: Path) -> None:
    base = ErrorModel.default()
    comps = dict(base.components)
    comps["EXX"] = (2.0e-4, 0.0)  # 200 µm/m: 20 µm per 100 mm interval
    model = ErrorModel(base.tool_chain, base.work_chain, comps, dict(base.squareness))
    write_fanuc(make_input(model), tmp_path, tables="lines")
    params = check_roundtrip(model, tmp_path)
    assert params["X"]["3623"] == "3"  # 20 units need m = 3 for at most 7 per point
    assert max(abs(v) for v in read_pitch(tmp_path / "PITCH.TXT").values()) <= 7


def test_reference_position_and_travel_not_on_the_interval(tmp_path: Path) -> None:
    model = ErrorModel.default()
    travel = dict(TRAVEL, X=(0.0, 1450.0))
    inp = make_input(model, travel=travel, pitch={"X": 50.0, "Y": 100.0, "Z": 100.0})
    ref = {"X": 725.0, "Y": 0.0, "Z": 0.0}
    write_fanuc(inp, tmp_path, interval={"X": 100.0, "Y": 100.0, "Z": 100.0},
                reference_position=ref, reference_point={"X": 100, "Y": 200, "Z": 300},
                tables="lines")
    params = check_roundtrip(model, tmp_path, travel=travel, ref=ref)
    assert (params["X"]["3620"], params["X"]["3621"], params["X"]["3622"]) == ("100", "93", "108")
    text = (tmp_path / "PARAMETERS.TXT").read_text(encoding="utf-8")
    assert "hold the edge value: -75, 1525 mm" in text


def test_bidirectional_tables(tmp_path: Path) -> None:
    model = ErrorModel.default()
    inp = make_input(model)
    q = inp.positions("X")
    backlash = 0.003 + 1e-6 * q  # mm: the negative-direction error differs by 3 µm + 1 µm/m
    rev_err = model.component("EXX", q) + backlash
    write_fanuc(inp, tmp_path, reverse={"X": rev_err}, tables="lines")
    data = read_pitch(tmp_path / "PITCH.TXT")
    params = read_parameters(tmp_path / "PARAMETERS.TXT")
    p = params["X"]
    assert p["3605#0"] == "1" and params["Y"]["3605#0"] == "0"
    assert int(p["3626"]) > int(params["Z"]["3622"])  # after every positive-direction table
    at_ref = int(p["3627"]) * UNIT * int(p["3623"])
    k, comp = compensation_at_points(data, p, first="3626", absolute_at_ref=at_ref)
    pos = k * interval_mm(p)
    truth = -(np.interp(np.clip(pos, *TRAVEL["X"]), q, rev_err) - 0.0)
    assert np.max(np.abs(comp - truth)) <= UNIT / 2 + 1e-12
    assert p["3627"] == "-3"  # −3 µm at the reference position


def test_bidirectional_tables_of_a_work_chain_axis(tmp_path: Path) -> None:
    """Review 5 F1: X in the work chain (it moves the workpiece): the negative-direction table
    holds +(EXX + backlash), the opposite sign of a tool-chain axis (the twin of LinuxCNC's
    work-chain reverse test); read back from PITCH.TXT by the manual's rules."""
    base = ErrorModel.default()
    model = ErrorModel(("Z",), ("Y", "X"), dict(base.components), dict(base.squareness))
    inp = make_input(model)
    q = inp.positions("X")
    backlash = 0.003 + 1e-6 * q
    rev_err = model.component("EXX", q) + backlash
    write_fanuc(inp, tmp_path, reverse={"X": rev_err}, tables="lines")
    check_roundtrip(model, tmp_path)  # the positive direction as before
    data = read_pitch(tmp_path / "PITCH.TXT")
    p = read_parameters(tmp_path / "PARAMETERS.TXT")["X"]
    at_ref = int(p["3627"]) * UNIT * int(p["3623"])
    k, comp = compensation_at_points(data, p, first="3626", absolute_at_ref=at_ref)
    truth = +np.interp(np.clip(k * interval_mm(p), *TRAVEL["X"]), q, rev_err)
    assert np.max(np.abs(comp - truth)) <= UNIT / 2 + 1e-12
    assert p["3627"] == "3"  # +3 µm at the reference position (−3 on a tool-chain X)


@pytest.mark.parametrize("options, message", [
    ({"interval": 1.0}, "beyond FANUC Series 0i's 0 … 1023"),
    ({"series": "31i"}, "series must be one of"),
    ({"detection_unit": 0.0}, "detection_unit: must be a positive"),
    ({"interval": {"X": 100.0005}}, "not a whole number of detection units"),
    ({"magnification": {"X": 101}}, "beyond parameter 3623"),
    ({"reference_point": {"X": 0, "Y": 10}}, "overlap"),
    ({"axis_numbers": {"X": 1, "Y": 1, "Z": 3}}, "not distinct"),
    ({"reference_position": {"X": -5.0}}, "outside the travel"),
])
def test_refusals_write_nothing(tmp_path: Path, options, message) -> None:
    inp = make_input(ErrorModel.default())
    out = tmp_path / "out"
    with pytest.raises(ExportError, match=re.escape(message)):
        write_fanuc(inp, out, **options)
    assert not out.exists()


def test_value_beyond_the_per_point_limit_is_refused(tmp_path: Path) -> None:
    base = ErrorModel.default()
    comps = dict(base.components)
    comps["EYY"] = (8.0e-3, 0.0)  # 8 mm/m: 800 units per interval, beyond 7 × 100
    model = ErrorModel(base.tool_chain, base.work_chain, comps, dict(base.squareness))
    with pytest.raises(ExportError, match=r"axis Y: a compensation value of .* beyond the 7"):
        write_fanuc(make_input(model), tmp_path / "o")
    assert not (tmp_path / "o").exists()
    # the engineer can raise the assumed limit when the control allows it
    plan = plan_fanuc(make_input(model), max_increment=127)
    assert plan["axes"]["Y"].magnification == 7


@pytest.mark.parametrize("name", ["bad\nname", "cr\rname", "tab\tname", "nul\x00",
                                  "sep\u2028x", "bidi\u202ex"])
def test_machine_names_that_could_break_a_file_are_refused(tmp_path: Path, name: str) -> None:
    import dataclasses

    with pytest.raises(ExportError, match="machine name"):  # refused at the input or here
        inp = dataclasses.replace(make_input(ErrorModel.default()), machine_name=name)
        write_fanuc(inp, tmp_path / "o")
    assert not (tmp_path / "o").exists()


def test_machine_name_only_in_the_parameters_text(tmp_path: Path) -> None:
    import dataclasses

    inp = dataclasses.replace(make_input(ErrorModel.default()), machine_name="Fräse 3 % (N1P9)")
    write_fanuc(inp, tmp_path)
    assert "Fräse 3 % (N1P9)" in (tmp_path / "PARAMETERS.TXT").read_text(encoding="utf-8")
    read_pitch(tmp_path / "PITCH.TXT")  # still only N…P… blocks between the % lines


def test_export_command_fanuc(model_json: Path, tmp_path: Path, capsys) -> None:  # noqa: F811
    from app.compensation import compensation_input, load_map
    from tests.test_export_linuxcnc import run_cli

    code, out, err = run_cli(["export", str(model_json), "--format", "fanuc", "-o",
                              str(tmp_path / "f"), "--tables", "lines",
                              "--extrapolation", "model"], capsys)
    assert code == 0, err
    assert "PITCH.TXT" in out and "PARAMETERS.TXT" in out
    data = read_pitch(tmp_path / "f" / "PITCH.TXT")
    params = read_parameters(tmp_path / "f" / "PARAMETERS.TXT")
    m, doc = load_map(model_json)
    inp = compensation_input(m, doc, doc["kinematics"]["pitch"])
    for axis in AXES:
        k, comp = compensation_at_points(data, params[axis])
        q, v = inp.component(f"E{axis}{axis}")
        pos = np.clip(k * interval_mm(params[axis]), q[0], q[-1])
        ref = np.clip(0.0, q[0], q[-1])
        truth = -(np.interp(pos, q, v) - np.interp(ref, q, v))
        assert np.max(np.abs(comp - truth)) <= UNIT * int(params[axis]["3623"]) / 2 + 1e-12
    # refused: one line, exit 2, nothing written
    code, out, err = run_cli(["export", str(model_json), "--format", "fanuc", "-o",
                              str(tmp_path / "g")], capsys)
    assert code == 0
    code, out, err = run_cli(["export", str(model_json), "--format", "fanuc", "-o",
                              str(tmp_path / "g")], capsys)
    assert code == 2 and "not empty" in err and len(err.strip().splitlines()) == 1


def test_least_squares_tables_are_what_the_sums_reproduce(tmp_path: Path) -> None:
    """Default (lsq): the control's sums reproduce −(fitted table − its value at the reference),
    and the fitted positioning tables leave less volumetric error than EXX… do. The fit is the
    one under FANUC's constraint (zero at the reference position, export_fit), so the value
    subtracted at the reference is 0 and the residual stated is what the tables leave."""
    from reports.export.tables import export_fit, fit_tables

    model = ErrorModel.default()
    inp = make_input(model)
    write_fanuc(inp, tmp_path)
    data = read_pitch(tmp_path / "PITCH.TXT")
    params = read_parameters(tmp_path / "PARAMETERS.TXT")
    fit = export_fit(inp, "fanuc")
    for axis in AXES:
        assert abs(np.interp(0.0, fit.positions[axis], fit.table(axis, axis))) < 1e-15
    for axis in AXES:
        k, comp = compensation_at_points(data, params[axis])
        pos = np.clip(k * interval_mm(params[axis]), *TRAVEL[axis])
        q, v = fit.positions[axis], fit.table(axis, axis)
        truth = -(np.interp(pos, q, v) - np.interp(0.0, q, v))
        assert np.max(np.abs(comp - truth)) <= UNIT * int(params[axis]["3623"]) / 2 + 1e-12
    lines = export_fit(inp, "fanuc", {"tables": "lines"})
    assert fit.rms_after < lines.rms_after
    free = fit_tables(inp, "positioning")  # without the constraint: leaves less, not more
    assert free.rms_after <= fit.rms_after + 1e-12
    text = (tmp_path / "PARAMETERS.TXT").read_text(encoding="utf-8")
    assert plan_fanuc(inp)["applied"].summary() in text
    assert "axis X nodes: measured 0..1500 mm" in text


# Minimum interval against rapid traverse. The rule, written from the FANUC parameter manuals'
# description of parameter 3624 (the figure is unverified here, docs/export-fanuc.md): the
# interval must be at least the axis's maximum feedrate (rapid traverse, mm/min) / 7500, mm.
def minimum_interval(rapid_mm_min: float) -> float:
    return rapid_mm_min / 7500.0


@pytest.mark.parametrize(("settings", "refused_axis"), [
    # the map's pitch, 100 mm, is the interval: 100 mm holds a rapid traverse of 750 m/min
    (["rapid_mm_min=750000"], None),                           # exactly the minimum: accepted
    (["rapid_mm_min=X=750001"], "X"),                          # 0.13 µm short: refused
    (["interval=X=20", "rapid_mm_min=X=150000,Y=30000"], None),  # 20 mm = 150000 / 7500
    (["interval=Y=20", "rapid_mm_min=X=30000,Y=150007.5"], "Y"),  # minimum 20.001 mm
])
def test_export_command_minimum_interval_for_the_rapid_traverse(
        model_json: Path, tmp_path: Path, capsys, settings, refused_axis) -> None:  # noqa: F811
    from tests.test_export_linuxcnc import run_cli

    out_dir = tmp_path / "f"
    args = ["export", str(model_json), "--format", "fanuc", "-o", str(out_dir)]
    for item in settings:
        args += ["--set", item]
    code, _out, err = run_cli(args, capsys)
    given = dict(s.split("=", 1) for s in settings)
    rapid = dict(p.split("=") for p in given["rapid_mm_min"].split(",")) \
        if "=" in given["rapid_mm_min"] else {a: given["rapid_mm_min"] for a in AXES}
    if refused_axis is None:
        assert code == 0, err
        params = read_parameters(out_dir / "PARAMETERS.TXT")
        for axis, value in rapid.items():
            assert interval_mm(params[axis]) >= minimum_interval(float(value)) - 1e-12
        text = (out_dir / "PARAMETERS.TXT").read_text(encoding="utf-8")
        assert text.count("checked against") == len(rapid)
        assert text.count("not checked (rapid_mm_min not given)") == 3 - len(rapid)
        read_pitch(out_dir / "PITCH.TXT")
        return
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    v = float(rapid[refused_axis])
    assert f"axis {refused_axis}: compensation interval" in lines[0]
    assert f"below the minimum {minimum_interval(v):.7g} mm" in lines[0]
    assert f"rapid traverse of {rapid[refused_axis]} mm/min" in lines[0]  # as given
    assert "parameter 3624" in lines[0]
    assert "Traceback" not in err and not out_dir.exists()


def test_rapid_traverse_refusal_names_a_loadable_interval(tmp_path: Path) -> None:
    """The interval the refusal proposes is accepted (whole detection units, ≥ the minimum)."""
    inp = make_input(ErrorModel.default())
    with pytest.raises(ExportError, match=r"at least ([\d.]+) mm$") as info:
        plan_fanuc(inp, rapid_mm_min={"Z": 1.0e6})
    least = float(re.search(r"at least ([\d.]+) mm$", str(info.value)).group(1))
    assert least >= minimum_interval(1.0e6) and least - UNIT < minimum_interval(1.0e6)
    plan = plan_fanuc(inp, rapid_mm_min={"Z": 1.0e6}, interval={"Z": least})
    assert plan["axes"]["Z"].interval == least
    with pytest.raises(ExportError, match=re.escape("rapid_mm_min.X: must be a positive")):
        plan_fanuc(inp, rapid_mm_min={"X": 0.0})


def read_back_residual(inp, out: Path, ref: dict[str, float]) -> tuple[float, float]:
    """(RMS, max) mm of what PITCH.TXT leaves of the modelled volumetric error, read back by
    the control's rules above (the sums at the compensation points ref + k·I, linear between
    them: docs/export-fanuc.md), on the grid every residual is stated on."""
    from reports.export.tables import evaluation_grid, fit_volume

    data = read_pitch(out / "PITCH.TXT")
    params = read_parameters(out / "PARAMETERS.TXT")
    grid = evaluation_grid(inp, fit_volume(inp))
    compensated = np.asarray(inp.volumetric(grid, np.zeros(3)), dtype=float).copy()
    for i, axis in enumerate(AXES):
        k, comp = compensation_at_points(data, params[axis])
        at = ref[axis] + k * interval_mm(params[axis])
        compensated[:, i] += np.interp(grid[:, i], at, comp)  # the correction is added
    left = np.linalg.norm(compensated, axis=1)
    return float(np.sqrt(np.mean(left**2))), float(left.max())


@pytest.mark.parametrize("interval", [100.0, 150.0, 30.0])
def test_stated_residual_is_what_pitch_txt_leaves_as_the_control_applies_it(
        tmp_path: Path, interval: float) -> None:
    """The residual PARAMETERS.TXT (and volmap export, and the report) states is that of the
    written PITCH.TXT read back by the control's rules, at FANUC's own compensation points:
    with an interval other than the map's 100 mm pitch they are not the fit's nodes (the old
    statement, the fit's own residual, was 0.066 µm RMS off at 150 mm)."""
    from reports.export.tables import export_fit

    inp = make_input(ErrorModel.default())  # pitch 100 mm
    write_fanuc(inp, tmp_path, interval=interval)
    rms, peak = read_back_residual(inp, tmp_path, {a: 0.0 for a in AXES})
    applied = plan_fanuc(inp, interval=interval)["applied"]
    assert applied.rms_after == pytest.approx(rms, abs=1e-12)
    assert applied.max_after == pytest.approx(peak, abs=1e-12)
    text = (tmp_path / "PARAMETERS.TXT").read_text(encoding="utf-8")
    assert (f"left by the tables: RMS {rms * 1e3:.2f} um, max {peak * 1e3:.2f} um (PITCH.TXT as "
            f"the control applies it") in text
    assert f"compensation points every X {interval:g}, Y {interval:g}, Z {interval:g} mm" in text
    fit = export_fit(inp, "fanuc")
    if interval == 150.0:  # a coarser interval than the pitch leaves more than the fit
        assert rms > fit.rms_after + 5e-5
    assert fit.summary() not in text  # no second, unlabelled figure


def test_export_command_states_the_read_back_residual(model_json: Path, tmp_path: Path,  # noqa: F811
                                                      capsys) -> None:
    from app.compensation import compensation_input, load_map
    from tests.test_export_linuxcnc import run_cli

    code, out, err = run_cli(["export", str(model_json), "--format", "fanuc", "-o",
                              str(tmp_path / "f"), "--set", "interval=150"], capsys)
    assert code == 0, err
    m, doc = load_map(model_json)
    inp = compensation_input(m, doc, doc["kinematics"]["pitch"])
    assert inp.pitch["X"] == 100.0 and inp.measured_range  # the fit over the measured range
    rms, peak = read_back_residual(inp, tmp_path / "f", {a: 0.0 for a in AXES})
    said = f"left by the tables: RMS {rms * 1e3:.2f} um, max {peak * 1e3:.2f} um (PITCH.TXT"
    assert said in out
    assert said in (tmp_path / "f" / "PARAMETERS.TXT").read_text(encoding="utf-8")
