"""Work done once per map: the design matrix's shared columns, the kept figures and fits.

Truth: the design matrix column by column from its definition (module docstring of
app/errormap/model.py: sign · f(q) · unit for a translation, sign · f(q) · unit × r_k for a
rotation), and the kept results against the same function computed afresh for a map or an
argument that differs (a result kept under too small a key would be handed to the wrong map).
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest
from test_errormap import OFFSETS3, TRAVEL, kinematics, machine_tool, measured

from app import paths
from app.compensation import compensation_input
from app.errormap import memo, volumetric
from app.errormap.identify import identify
from app.errormap.model import (
    AXES,
    COMPONENTS,
    FRAME,
    ROTATION,
    TRANSLATION,
    Kinematics,
    basis,
    design,
    evaluate,
    parameters,
    shared_design,
)
from reports.export import tables

PITCH = {"X": 100.0, "Y": 100.0, "Z": 100.0}
REGION = {"X": (150.0, 1350.0), "Y": (120.0, 1080.0), "Z": (-900.0, -100.0)}


def column(kin: Kinematics, par, p: np.ndarray, t: np.ndarray) -> np.ndarray:
    """One column of the design, (n, 3), from the definition alone."""
    arms = kin.lever_arms(p, t)
    out = np.zeros((len(p), 3))
    if par.name in COMPONENTS:
        axis = par.name[2]
        f = basis(kin, par.name, par.order, p[:, AXES.index(axis)])
        unit = np.zeros(3)
        if par.name[:2] in TRANSLATION:
            unit[TRANSLATION.index(par.name[:2])] = 1.0
            return kin.sign(axis) * f[:, None] * unit
        unit[ROTATION.index(par.name[:2])] = 1.0
        return kin.sign(axis) * f[:, None] * np.cross(unit, arms[axis])
    if par.name == "EC0Y":
        out[:, 0] = -p[:, 1]
    elif par.name == "EB0Z":
        out[:, 0] = p[:, 2]
    elif par.name == "EA0Z":
        out[:, 1] = -p[:, 2]
    elif par.name in FRAME[:3]:
        out[:, FRAME.index(par.name)] = 1.0
    else:
        unit = np.zeros(3)
        unit[FRAME.index(par.name) - 3] = 1.0
        out = np.cross(unit, p + t)
    return out


@pytest.mark.parametrize("basis_kind", ["legendre", "bspline"])
@pytest.mark.parametrize("chains", [(("Y", "X", "Z"), ()), (("Z",), ("Y", "X"))],
                         ids=["bridge-cmm", "machine-tool"])
def test_design_is_its_definition_column_by_column(basis_kind: str, chains) -> None:
    # the shared basis values and lever-arm directions must be the same numbers, bit for bit
    # (the straightness B-splines lose their slope: a basis shared with EXX would be wrong)
    kin = Kinematics(*chains, TRAVEL, (0.0, 0.0, 0.0), basis=basis_kind)
    params = parameters(4, kin=kin)
    rng = np.random.default_rng(3)
    p = rng.uniform([0, 0, -1000], [1500, 1200, 0], (200, 3))
    p[:5] = 0.0  # the reference position: every component zero there
    t = rng.uniform(-150, 150, (200, 3))
    A = design(kin, params, p, t)
    expected = np.stack([column(kin, q, p, t) for q in params], axis=-1)
    assert A.tobytes() == expected.tobytes()


@pytest.mark.parametrize("basis_kind", ["legendre", "bspline"])
@pytest.mark.parametrize("chains", [(("Y", "X", "Z"), ()), (("Z",), ("Y", "X"))],
                         ids=["bridge-cmm", "machine-tool"])
def test_the_error_without_the_design_matrix_is_its_product(basis_kind: str, chains) -> None:
    """``evaluate`` (the map's error, the volumetric max's refinement) against design @ θ:
    every component, squareness and frame term, a reference off the origin, positions beyond
    the travel, tool offsets; the same sum in another order, so equal to 1e-12 of |Δp|
    (rounding leaves ~1e-16)."""
    kin = Kinematics(*chains, TRAVEL, (100.0, 50.0, -20.0), basis=basis_kind)
    rng = np.random.default_rng(6)
    p = rng.uniform([-100, -100, -1100], [1600, 1300, 100], (500, 3))
    t = rng.uniform(-150, 150, (500, 3))
    for frame in (True, False):
        params = parameters(4, frame=frame, kin=kin)
        for _ in range(3):
            coef = np.array([rng.normal(0.0, 5e-3 if q.name[1] in "XYZ" or q.name[0] == "T"
                                        else 5e-6) for q in params])
            expected = design(kin, params, p, t) @ coef
            got = evaluate(kin, params, coef, p, t)
            assert np.abs(got - expected).max() <= 1e-12 * np.abs(expected).max()
            one = [j for j, q in enumerate(params) if q.name[:2] in ("EB", "RZ")]  # a subset
            sub = [params[j] for j in one]
            np.testing.assert_allclose(evaluate(kin, sub, coef[one], p, t),
                                       design(kin, sub, p, t) @ coef[one], rtol=0,
                                       atol=1e-12 * np.abs(expected).max())


def test_the_volumetric_max_refined_without_design_matrices_is_the_same(monkeypatch) -> None:
    """The refinement between the nodes evaluates the error without design matrices: the same
    place and, to 1e-12, the same max and u as refined through design @ θ, on random maps
    whose maxima lie inside, on faces, edges and corners."""
    from app.errormap.identify import ErrorMap

    kin = Kinematics(("Y", "X", "Z"), (), TRAVEL, (0.0, 0.0, 0.0))
    params = parameters(4, frame=False, kin=kin)
    rng = np.random.default_rng(7)
    maps = [ErrorMap(kin, 4, params, np.array([rng.normal(0.0, 5e-3 if q.name[1] in "XYZ"
                                                          else 5e-6) for q in params]),
                     np.eye(len(params)) * 1e-12, {}, np.zeros((0, 3)), 0.0, 1)
            for _ in range(6)]
    args = (PITCH, REGION, (0.0, 0.0, -100.0))
    fast = [volumetric._volumetric_with_u(m, *args) for m in maps]
    monkeypatch.setattr(volumetric, "evaluate",
                        lambda kin, params, coef, p, t: design(kin, params, p, t) @ coef)
    for m, got in zip(maps, fast, strict=True):
        ref = volumetric._volumetric_with_u(m, *args)
        assert got["at_mm"] == ref["at_mm"]
        for key in ("max_um", "u_max_um", "rms_um", "u_rms_um"):
            assert got[key] == pytest.approx(ref[key], rel=1e-12, abs=0), key


@pytest.fixture(scope="module")
def a_map():
    p, t, d, cov = measured(machine_tool(), OFFSETS3)
    return identify(kinematics(machine_tool()), p, t, d, cov, degree=3)


def changed(m, k: int = 0, by: float = 1e-6):
    coef = m.coef.copy()
    coef[k] += by
    return dataclasses.replace(m, coef=coef)


def test_a_kept_volumetric_figure_is_the_one_computed_afresh(a_map) -> None:
    volumetric._FIGURES.clear()
    first = volumetric.volumetric_with_u(a_map, PITCH, REGION)
    assert volumetric._FIGURES.misses == 1
    for _ in range(2):  # what a caller does with its copy does not reach the next one
        first["max_um"] = first["at_mm"][0] = -1.0
        first = volumetric.volumetric_with_u(a_map, PITCH, REGION)
    again = volumetric.volumetric_with_u(a_map, PITCH, REGION)
    assert volumetric._FIGURES.hits == 3
    assert again == volumetric.with_lack_of_fit(  # the kept part, then the fit's own term
        volumetric._volumetric_with_u(a_map, PITCH, REGION, (0.0, 0.0, 0.0)), a_map)
    # a changed map, pitch, region or tool offset is another figure
    other = changed(a_map, by=2e-5)
    for args in [(other, PITCH, REGION), (a_map, {**PITCH, "Z": 50.0}, REGION),
                 (a_map, PITCH, {**REGION, "Z": (-800.0, -100.0)}),
                 (a_map, PITCH, REGION, (0.0, 0.0, -100.0))]:
        got = volumetric.volumetric_with_u(*args)
        fresh = volumetric.with_lack_of_fit(volumetric._volumetric_with_u(
            *args, *([(0.0, 0.0, 0.0)] if len(args) == 3 else [])), args[0])
        assert got == fresh and got != again
    cov = a_map.cov.copy()
    cov[0, 0] *= 4.0  # u depends on the covariance too
    wider = volumetric.volumetric_with_u(dataclasses.replace(a_map, cov=cov), PITCH, REGION)
    assert wider["max_um"] == again["max_um"] and wider["u_max_um"] != again["u_max_um"]


def test_a_kept_table_fit_is_the_one_computed_afresh(a_map) -> None:
    tables._FITS.clear()
    data = {"measured_range_mm": {a: list(v) for a, v in REGION.items()}}
    inp = compensation_input(a_map, data, PITCH)
    fit = tables.fit_tables(inp, "cross")
    for _ in range(2):  # a writer changing its copy changes nobody else's
        fit.tables[("X", "X")][:] = 0.0
        fit = tables.fit_tables(inp, "cross")
    again = tables.fit_tables(inp, "cross")
    assert tables._FITS.hits == 3
    fresh = tables._fit_tables(inp, "cross", "lsq", None, None, "hold", False, False, None)
    for key in fresh.tables:
        assert again.tables[key].tobytes() == fresh.tables[key].tobytes()
    assert (again.rms_after, again.max_after) == (fresh.rms_after, fresh.max_after)
    # other options, another map, another tool offset: another fit
    for other, kwargs in [(inp, {"structure": "positioning"}),
                          (inp, {"structure": "cross", "without_squareness": True}),
                          (compensation_input(changed(a_map, by=2e-5), data, PITCH), {}),
                          (compensation_input(a_map, data, PITCH, (0.0, 0.0, -100.0)), {})]:
        got = tables.fit_tables(other, **({"structure": "cross"} | kwargs))
        assert not all(np.array_equal(got.tables.get(k), v) for k, v in again.tables.items())
    # an input whose error is not a map's (no fingerprint) is never kept
    plain = dataclasses.replace(inp, volumetric=lambda p, t: a_map.error(p, t))
    n = len(tables._FITS._kept)
    tables.fit_tables(plain, "cross")
    assert len(tables._FITS._kept) == n


def test_a_kept_design_matrix_is_the_one_computed_afresh() -> None:
    """The design matrices kept for the volumetric figures' fixed grids: equal inputs (other
    objects with the same numbers) get the kept matrix, read-only; a position moved by one
    ulp, another tool offset, parameter list or kinematics is another matrix."""
    from app.errormap.model import _DESIGNS

    kin = Kinematics(("Y", "X", "Z"), (), TRAVEL, (0.0, 0.0, 0.0))
    params = parameters(3, kin=kin)
    rng = np.random.default_rng(4)
    p = rng.uniform([0, 0, -1000], [1500, 1200, 0], (300, 3))
    t = np.broadcast_to(np.array([0.0, 0.0, -100.0]), p.shape)  # as volumetric passes it
    _DESIGNS.clear()
    first = shared_design(kin, params, p, t)
    assert first.tobytes() == design(kin, params, p, t).tobytes()
    with pytest.raises(ValueError):
        first[0, 0, 0] = 1.0  # a caller cannot change what the next one gets
    again = shared_design(dataclasses.replace(kin), list(params), p.copy(),
                          np.broadcast_to(np.array([0.0, 0.0, -100.0]), p.shape))
    assert again is first and _DESIGNS.hits == 1
    moved = p.copy()
    moved[7, 1] = np.nextafter(moved[7, 1], np.inf)
    for args in [(kin, params, moved, t), (kin, params, p, t + 1.0),
                 (kin, params[:-1], p, t), (kin, parameters(4, kin=kin), p, t),
                 (dataclasses.replace(kin, reference=(1.0, 0.0, 0.0)), params, p, t),
                 (dataclasses.replace(kin, tool_chain=("Z",), work_chain=("Y", "X")), params,
                  p, t)]:
        got = shared_design(*args)
        assert got.tobytes() == design(*args).tobytes() and got.tobytes() != first.tobytes()
    assert _DESIGNS.hits == 1
    small = memo.ArrayMemo(limit=3 * first.nbytes)  # the oldest dropped beyond the limit
    for k in range(5):
        small.get(k, lambda: np.zeros_like(first))
    assert list(small._kept) == [2, 3, 4]


def test_volumetric_figures_do_not_depend_on_the_kept_design_matrices(a_map) -> None:
    """Bit for bit: a figure computed with every design matrix afresh, and with the matrices
    another map of the same machine left (its grid and quadrature points are the same)."""
    from app.errormap.model import _DESIGNS

    args = (PITCH, REGION, (0.0, 0.0, -100.0))
    _DESIGNS.clear()
    cold = volumetric._volumetric_with_u(a_map, *args)
    assert _DESIGNS.misses == 2 and _DESIGNS.hits == 1  # nodes, quadrature (twice)
    other = changed(a_map, by=2e-5)
    warm = volumetric._volumetric_with_u(other, *args)
    assert _DESIGNS.misses == 2 and _DESIGNS.hits == 4
    _DESIGNS.clear()
    assert volumetric._volumetric_with_u(other, *args) == warm
    assert volumetric._volumetric_with_u(a_map, *args) == cold != warm


def test_probe_skipped_only_for_a_session_this_process_wrote_unchanged(tmp_path, monkeypatch
                                                                       ) -> None:
    forks: list[str] = []

    def fork() -> int:  # the child would only read and _exit(0)
        forks.append("fork")
        return 99999

    monkeypatch.setattr(paths, "READ_TIMEOUT_S", 60.0)
    monkeypatch.setattr(os, "fork", fork)
    monkeypatch.setattr(os, "waitpid", lambda pid, flags: (pid, 0))
    f = tmp_path / "session.h5"
    f.write_bytes(b"x" * 100)
    paths.probe_read(f, lambda: None)
    assert forks == ["fork"]  # a file from elsewhere: probed
    paths.written_here(f)
    paths.probe_read(f, lambda: None)
    assert forks == ["fork"]  # the one just written: not probed
    with open(f, "r+b") as fh:  # changed in place by another writer, same size
        fh.write(b"y")
    paths.probe_read(f, lambda: None)
    assert forks == ["fork", "fork"]
    paths.written_here(f)
    g = tmp_path / "other.h5"
    g.write_bytes(f.read_bytes())
    os.replace(g, f)  # replaced by another file (same bytes, new inode)
    paths.probe_read(f, lambda: None)
    assert forks == ["fork"] * 3
    fifo = tmp_path / "fifo.h5"
    os.mkfifo(fifo)  # never opened for reading by the trust check (it would block)
    assert paths._signature(fifo) is None


def test_probe_skipped_for_a_file_a_probe_read_to_the_end_unchanged(tmp_path, monkeypatch
                                                                    ) -> None:
    """The second read of one file in one command (export: the machine file, then the map)
    is not probed again when a probe read it to the end and the file is as it was; a probe
    that ended by a signal (HDF5 crashed) leaves nothing trusted, and a changed file is
    probed again."""
    forks: list[int] = []
    status = {"now": 0}

    def fork() -> int:
        forks.append(1)
        return 99999

    monkeypatch.setattr(paths, "READ_TIMEOUT_S", 60.0)
    monkeypatch.setattr(paths, "_PROBED", {})
    monkeypatch.setattr(os, "fork", fork)
    monkeypatch.setattr(os, "waitpid", lambda pid, flags: (pid, status["now"]))
    f = tmp_path / "elsewhere.h5"
    f.write_bytes(b"z" * 100)
    status["now"] = 11  # the child died of SIGSEGV
    for k in (1, 2):
        with pytest.raises(paths.InputError, match="crashes HDF5"):
            paths.probe_read(f, lambda: None)
        assert len(forks) == k  # a crash is not remembered: probed (and refused) again
    status["now"] = 0
    for _ in range(3):
        paths.probe_read(f, lambda: None)
    assert len(forks) == 3  # probed once, then trusted
    with open(f, "r+b") as fh:
        fh.write(b"y")
    paths.probe_read(f, lambda: None)
    assert len(forks) == 4


def test_nothing_kept_for_mutation_testing(a_map, monkeypatch) -> None:
    monkeypatch.setenv("VOLMAP_NO_MEMO", "1")
    volumetric._FIGURES.clear()
    for _ in range(2):
        volumetric.volumetric_with_u(a_map, PITCH, REGION)
    assert volumetric._FIGURES.hits == 0 and not volumetric._FIGURES._kept


def test_fingerprint_is_the_maps_numbers(a_map) -> None:
    assert memo.fingerprint(a_map) == memo.fingerprint(dataclasses.replace(a_map))
    assert memo.fingerprint(changed(a_map, by=1e-15)) != memo.fingerprint(a_map)
    kin = a_map.kinematics
    moved = dataclasses.replace(a_map, kinematics=dataclasses.replace(
        kin, reference=(1.0, 0.0, 0.0)))
    assert memo.fingerprint(moved) != memo.fingerprint(a_map)


def test_datum_free_figures_do_not_depend_on_the_kept_design_matrices(a_map, monkeypatch
                                                                      ) -> None:
    """Bit for bit: the datum-free figures, the tables' residual with its u, the region
    squareness and the reference spread at two tool offsets computed with every design matrix
    by :func:`design` itself (nothing shared), cold (nothing kept yet), and warm (the region's
    node and quadrature designs left by another map of the same machine)."""
    from app.errormap import datum
    from app.errormap.model import _DESIGNS

    axes = volumetric.region_axes(a_map, PITCH, REGION)

    def other(p):  # a fixed field (what tables describe), mm
        return 1e-3 * np.column_stack([np.sin(p[:, 0] / 300.0), p[:, 1] / 1200.0,
                                       np.cos(p[:, 2] / 250.0)])

    def figures(m) -> list:
        return [[datum._datum_free(m, PITCH, REGION, t),
                 datum.residual_free_with_u(m, axes, t, other),
                 datum._reference_spread(m, PITCH, REGION, t)]
                for t in ((0.0, 0.0, -100.0), (0.0, 0.0, 0.0))] + [
            datum.region_squareness(m, PITCH, REGION)]

    with monkeypatch.context() as mp:
        mp.setattr(volumetric, "shared_design", design)
        afresh = figures(a_map)
    _DESIGNS.clear()
    cold = figures(a_map)
    assert _DESIGNS.hits > 0  # the region's grids were shared between the calls
    figures(changed(a_map, by=2e-5))
    warm = figures(a_map)

    def same(a, b) -> None:
        if isinstance(a, dict):
            assert a.keys() == b.keys()
            for k in a:
                same(a[k], b[k])
        elif isinstance(a, tuple | list):
            assert len(a) == len(b)
            for x, y in zip(a, b, strict=True):
                same(x, y)
        elif isinstance(a, np.ndarray):
            assert a.dtype.kind == "f" and a.tobytes() == b.tobytes()
        else:
            assert a == b or (a != a and b != b)

    same(cold, afresh)
    same(warm, afresh)


def test_a_kept_largest_u_and_reference_spread_are_the_ones_computed_afresh(a_map) -> None:
    from app.errormap import datum

    volumetric._FIGURES.clear()
    datum._FIGURES.clear()
    for _ in range(2):
        u = volumetric.largest_u(a_map, PITCH, REGION)
        spread = datum.reference_spread(a_map, PITCH, REGION)
        spread["max_um"] = -1.0  # a caller's copy
    assert volumetric._FIGURES.hits == 1 and datum._FIGURES.hits == 1
    assert u == volumetric._largest_u(a_map, PITCH, REGION, (0.0, 0.0, 0.0))
    assert (datum.reference_spread(a_map, PITCH, REGION)
            == datum._reference_spread(a_map, PITCH, REGION, (0.0, 0.0, 0.0)))
    # another map, covariance, pitch, region or tool offset is another figure
    cov = a_map.cov.copy()
    cov[5, 5] *= 9.0
    wider = dataclasses.replace(a_map, cov=cov)
    assert volumetric.largest_u(wider, PITCH, REGION) == volumetric._largest_u(
        wider, PITCH, REGION, (0.0, 0.0, 0.0)) != u
    for args in [(changed(a_map, by=2e-5), PITCH, REGION), (a_map, {**PITCH, "Z": 50.0}, REGION),
                 (a_map, PITCH, {**REGION, "Z": (-800.0, -100.0)})]:
        assert volumetric.largest_u(*args) == volumetric._largest_u(*args, (0.0, 0.0, 0.0))
        assert (datum.reference_spread(*args)
                == datum._reference_spread(*args, (0.0, 0.0, 0.0)))
    t = (0.0, 0.0, -100.0)
    assert volumetric.largest_u(a_map, PITCH, REGION, t) == volumetric._largest_u(
        a_map, PITCH, REGION, t) != u
