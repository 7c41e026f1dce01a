"""SINUMERIK ``reference_point``: every table pinned to zero at its input axis's reference point
(docs/export-sinumerik.md "Loading"; reports/export/tables.py (2), (3), (5)).

The consumer's rules: the files read back by the K3 rules of tests/test_export_sinumerik.py
(point N at MIN + N·STEP, linear between, end values beyond; the MSEC of an axis and every CEC
table whose output it is add up): with every axis at its reference point the tables add
nothing on any axis (K3 recommends zero at the reference point: MSEC becomes active once the
axis is referenced and steps it by the value there), and each table is zero at its input's
reference point whatever the other axes' positions. The fit is the least-squares minimum
under those constraints (random perturbations that keep them cost more), and a reference
point beyond the measured range costs nothing inside it (the nodes there are the free fit's).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from drivers.sim.machine_model import ErrorModel
from reports.export.base import AXES, ExportError
from reports.export.sinumerik import write_sinumerik
from reports.export.stated import stated
from reports.export.tables import _hat, _hold_matrix, export_fit
from tests.test_export_sinumerik import NAMES, control_error, make_input, read_export
from tests.test_tables_fit import objective

MEASURED = {"X": (150.0, 1350.0), "Y": (120.0, 1080.0), "Z": (-900.0, -100.0)}
INSIDE = {"X": 600.0, "Y": 500.0, "Z": -400.0}     # reference points in the measured range
OUTSIDE = {"X": 0.0, "Y": 0.0, "Z": 0.0}          # the travel's ends: the usual place


def _inp():
    return dataclasses.replace(make_input(ErrorModel.default()), measured_range=MEASURED,
                               reference={"X": 0.0, "Y": 0.0, "Z": 0.0})


@pytest.mark.parametrize("ref", [INSIDE, OUTSIDE, {"X": 1500.0, "Y": 600.0, "Z": -1000.0}])
def test_the_tables_add_nothing_at_the_reference_points(tmp_path, ref) -> None:
    inp = _inp()
    files = write_sinumerik(inp, tmp_path, reference_point=ref)
    enc, cec, _ = read_export(files)
    at = {a: float(ref[a] if isinstance(ref, dict) else ref) for a in AXES}
    # each table zero at its input's reference point (6 decimals: 0.5 nm)
    for name, table in enc.items():
        a = {v: k for k, v in NAMES.items()}[name]
        assert abs(table.at(np.array([at[a]]))[0]) <= 5e-7, (name, table.at(np.array([at[a]])))
    for t, (i, _o, table) in cec.items():
        a = {v: k for k, v in NAMES.items()}[i]
        assert abs(table.at(np.array([at[a]]))[0]) <= 5e-7, t
    p = np.array([[at[a] for a in AXES]])
    assert np.abs(control_error(enc, cec, p)).max() <= 3.5e-6  # 7 tables' rounding at most
    # unpinned they are not (the case the option is for): micrometres at the same place
    free = write_sinumerik(inp, tmp_path / "free")
    fe, fc, _ = read_export(free)
    assert np.abs(control_error(fe, fc, p)).max() > 1e-3
    text = files[0].read_text()
    assert "; pinned: every table is zero at its input axis's reference point (X1 " in text
    assert "not zero at" not in text  # the warning of unpinned tables
    assert "not zero at the map's reference position" in free[0].read_text()
    assert "--set reference_point=X=...,Y=...,Z=... pins the SINUMERIK" in free[0].read_text()


def test_pinned_inside_is_the_constrained_least_squares_minimum() -> None:
    """Reference points inside the measured range: the joint fit (5) under the constraints;
    40 random perturbations that keep every table zero there cost more, and the free fit's
    tables shifted to zero there (what a controller's 'subtract the value' would do) too."""
    inp = _inp()
    fit = export_fit(inp, "sinumerik", {"reference_point": INSIDE})
    free = export_fit(inp, "sinumerik")
    for (i, _o), v in fit.tables.items():
        assert abs(np.interp(INSIDE[i], fit.positions[i], v)) < 1e-12
    best = objective(inp, fit, fit.tables)
    assert objective(inp, free, free.tables) <= best
    rng = np.random.default_rng(5)
    for _ in range(40):
        step = {}
        for (i, o), v in fit.tables.items():
            a = _hold_matrix(fit.positions[i], fit.status[i], fit.volume[i])
            c = _hat(fit.positions[i], np.array([INSIDE[i]])).toarray()[0] @ a
            d = rng.standard_normal(v.size)
            d -= c * (c @ d) / (c @ c)
            step[(i, o)] = v + 1e-4 * (a @ d)
        assert objective(inp, fit, step) > best
    shifted = {k: v - np.interp(INSIDE[k[0]], free.positions[k[0]], v)
               for k, v in free.tables.items()}
    assert objective(inp, fit, shifted) > best
    print(f"pinned inside: left RMS {fit.rms_after * 1e3:.3f} um (free "
          f"{free.rms_after * 1e3:.3f}); datum-free {fit.rms_recheck * 1e3:.3f} um (free "
          f"{free.rms_recheck * 1e3:.3f})")


def test_pinned_beyond_the_measured_range_costs_nothing_inside_it(tmp_path) -> None:
    """Reference points at the travel's ends (0, 0, 0; measured from 150, 120, −100): the
    nodes inside the measured range are the free fit's, so the stated residual is the same;
    the held nodes go linearly to zero there ('to zero' nodes), said in the header, with the
    warning that this travel is not measured."""
    inp = _inp()
    fit = export_fit(inp, "sinumerik", {"reference_point": OUTSIDE})
    free = export_fit(inp, "sinumerik")
    for a in AXES:
        inside = fit.status[a] == "measured"
        for (i, o), v in fit.tables.items():
            if i == a:
                # the free fit's nodes up to a constant (which its fit moves into the MSEC
                # table; the pinned tables keep theirs): the sum inside is the same
                assert np.ptp(v[inside] - free.tables[(i, o)][inside]) < 1e-12, (i, o)
    from reports.export.tables import table_sum

    g = np.stack(np.meshgrid(*(np.linspace(*MEASURED[a], 7) for a in AXES), indexing="ij"),
                 axis=-1).reshape(-1, 3)
    np.testing.assert_allclose(table_sum(fit.tables, fit.positions, g),
                               table_sum(free.tables, free.positions, g), rtol=0, atol=1e-12)
    assert fit.rms_after == pytest.approx(free.rms_after, abs=1e-12)
    said = stated(inp, "sinumerik", {"reference_point": OUTSIDE})
    warned = [w.text for w in said["warnings"] if "pinned to zero at the reference" in w.text]
    assert len(warned) == 1 and "X = 0 mm (measured 150..1350 mm)" in warned[0]
    assert not any("not zero at" in w.text for w in said["warnings"])
    files = write_sinumerik(inp, tmp_path, reference_point=OUTSIDE)
    text = files[1].read_text()
    assert "to zero 0 mm" in text or "to zero 0" in text, text
    assert warned[0] in text


def test_reference_points_are_checked(tmp_path, capsys) -> None:
    inp = _inp()
    with pytest.raises(ExportError, match=r"reference_point.X: 1600 mm is outside the travel "
                                          r"0..1500 mm"):
        write_sinumerik(inp, tmp_path, reference_point={"X": 1600.0, "Y": 0.0, "Z": 0.0})
    with pytest.raises(ExportError, match="reference_point with squareness=separate"):
        write_sinumerik(inp, tmp_path, reference_point=0.0, squareness="separate")
    with pytest.raises(ExportError, match=r"reference_point\.Y must be a finite number"):
        write_sinumerik(inp, tmp_path, reference_point={"Y": float("nan")})
    assert list(tmp_path.iterdir()) == []
