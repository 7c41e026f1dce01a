"""``volmap map`` (error map from a session or measurement table) and ``volmap predict``."""

from __future__ import annotations

import json
from pathlib import Path

import click

from app.cli.options import (
    DECIMAL,
    integer,
    refuse_other_machine,
    refuse_stored,
    refuse_untestable,
    sigma_in_range,
)
from app.errors import InputError, VolmapError
from app.exclude import exclude_option
from app.paths import (
    check_input,
    guard_folder,
    guard_outputs,
    refuse_earlier_results,
    remove_stale,
)


def model_text(model: dict) -> str:
    """model.json as written into the map folder and stored in the session, byte for byte
    the same, so the SHA-256 an export's README.txt gives of a session's map is
    ``sha256sum`` of the folder's model.json (review 3, finding 16)."""
    return json.dumps(model, indent=1) + "\n"


MAP_FILES = ("components.csv", "model.json", "volumetric.csv", "summary.json")
DIRECT_FILES = ("stations.csv", "residuals.csv")
"""What ``volmap map --direct`` writes into --out beside MAP_FILES."""

PREDICT_FORMAT = "%.6f"
"""dx … uz in mm to 1 nm: a map's u is 0.01–1 µm (tests), so u keeps at least 2 significant
digits, and the rounding (uniform, σ = 0.29 nm) adds under 0.05 % to the smallest u in
quadrature (GUM 7.2.6: the value to the last digit of its u)."""


def load_table(path: Path, exclude: tuple[str, ...] = ()):
    """A measurement table from a session (HDF5) or a CSV (without the ``--exclude``d
    readings, app/exclude.py), the session's plan text, whether it is a session, and the
    session (None for a CSV)."""
    from app.exclude import session_excluding, table_excluding
    from app.measurements import read_measurements

    if path.exists() and not path.is_dir():
        check_input(path)  # a FIFO would block the read below for ever (issue 11)
    try:
        with open(path, "rb") as f:
            is_session = f.read(8) == b"\x89HDF\r\n\x1a\n"
    except OSError:
        is_session = False
    if is_session:
        from app.session import read_session

        stored = read_session(path)
        return session_excluding(stored, exclude)[0], stored.plan_text, True, stored
    return table_excluding(read_measurements(path), exclude)[0], "", False, None


def refuse_stored_map(path: Path, stored, force: bool) -> str | None:
    """Refuse replacing the map a session holds (``/results/map``) without ``--force``; with it,
    what is replaced (:func:`app.cli.options.refuse_stored`)."""
    if stored is None or "map" not in stored.results:
        return None
    try:
        old = json.loads(stored.results["map"].attrs.get("summary_json", "{}"))
    except (TypeError, ValueError):
        old = {}
    old = old if isinstance(old, dict) else {}
    detail = ", ".join(str(v) for v in (f"degree {old['degree']}" if "degree" in old else None,
                                        old.get("basis")) if v)
    return refuse_stored(path, stored, "map", force, detail)


def session_machine(path: Path, is_session: bool):
    """The machine file a session holds (``volmap map`` without ``--machine``)."""
    import tempfile

    from app.session import read_session
    from procedures.machine import load_machine

    text = read_session(path).machine_text if is_session else ""
    if not text:
        raise InputError("--machine MACHINE.toml is needed: "
                         + ("the session holds no machine file (imported from a table?)"
                            if is_session else "a measurement table names no machine file"),
                         path=str(path))
    with tempfile.TemporaryDirectory() as folder:
        machine = Path(folder) / "machine.toml"
        machine.write_text(text, encoding="utf-8")
        return load_machine(machine)


def point_geometry(table, net):
    """Commanded x, y, z and tool offset t of every point of ``net`` (first row of each)."""
    import numpy as np

    frame = table.frame.drop_duplicates("point").set_index("point")
    rows = frame.loc[net.point_ids]
    return (rows[["x", "y", "z"]].to_numpy(float), rows[["tx", "ty", "tz"]].to_numpy(float)
            if "tx" in rows else np.zeros((len(rows), 3)))


def _floats3(text: str, flag: str) -> tuple[float, float, float]:
    from app.cells import offset_flag

    return offset_flag(text, flag)


class MapRefused(VolmapError):
    """The data cannot support the map (docs/errormap.md, "Refusals"): exit 1, nothing written."""

    exit_code = 1


COMPONENT_FORMAT = {"mm": "%.6f", "rad": "%.9f"}
"""components.csv value and u: mm to 1 nm, rad to 1 nrad; a component's u is 0.01–1 µm or
0.01–1 µrad, so u keeps at least 2 significant digits (GUM 7.2.6) and the rounding adds under
0.05 % to it in quadrature."""

U_CONTENTS = ("u contains what the map's summary.json uncertainty_contents lists: the random "
              "component from the stated instrument sigma and the Type B terms the machine file "
              "and plan state; not the tracker scale, the machine temperature or the reflector "
              "centring unless stated there; u of the error relative to the reference position "
              "(zero there)")
"""What every CSV's u contains (review 2, finding 36: the files stated its coverage only)."""


def with_u_note(comments: tuple[str, ...], m, adjustment: dict | None = None
                ) -> tuple[str, ...]:
    """``comments`` with, after :data:`U_CONTENTS`, what the data did to the u of map ``m``
    (scaled by σ0 or the Birge ratio, the lack of fit not in it:
    :func:`app.uncertainty_scope.csv_note`; review 2, finding 12)."""
    from app.uncertainty_scope import csv_note

    note = csv_note({"covariance_scale": m.cov_scale,
                     "residuals_explained": m.residuals_explained,
                     "residual_max_mm": m.residual_max_mm}, adjustment)
    if not note:
        return comments
    at = comments.index(U_CONTENTS) + 1
    return (*comments[:at], note, *comments[at:])

COMPONENT_COMMENTS = (
    "units: position mm; value and u in the row's unit: mm for EXX, EYX, EZX, ... "
    "(positioning, straightness), rad for EAX, EBX, ECX, ... (rotations) and the squareness "
    "EC0Y, EB0Z, EA0Z (one row each, no position)",
    "value: the component error (ISO 230-1, error = actual - nominal; correction = -error), "
    "zero at the machine file's reference position",
    "u: standard uncertainty (1 sigma, k = 1) from the map's covariance",
    U_CONTENTS,
    "identifiable: 1 = the data determine the component (summary.json determined); "
    "determined: 1 = identifiable and the position inside the measured range; "
    "extrapolated: 1 = outside the measured range of its axis",
)

SQUARENESS_PLANE = {"EC0Y": "XY", "EB0Z": "XZ", "EA0Z": "YZ"}


def _component_rows(m, claims, travel, pitch):
    """components.csv columns: every component at the pitch over its axis' travel, then the
    squareness (one row each)."""
    import numpy as np

    from app.errormap.model import AXES, COMPONENTS, SQUARENESS

    rows = {"axis": [], "position": [], "component": [], "value": [], "u": [], "determined": [],
            "extrapolated": [], "unit": [], "identifiable": []}

    def add(axis, q, name, v, u, outside, unit):
        known = claims.determined(name)
        fmt = COMPONENT_FORMAT[unit]
        rows["axis"] += [axis] * len(q)
        rows["position"] += list(q)
        rows["component"] += [name] * len(q)
        rows["value"] += [fmt % x for x in v]
        rows["u"] += [fmt % x for x in u]
        rows["determined"] += (known & ~outside).astype(int).tolist()
        rows["extrapolated"] += outside.astype(int).tolist()
        rows["unit"] += [unit] * len(q)
        rows["identifiable"] += [int(known)] * len(q)

    for a in AXES:
        lo, hi = travel[a]
        q = np.linspace(lo, hi, round((hi - lo) / pitch[a]) + 1)
        mlo, mhi = claims.measured_range[a]
        outside = (q < mlo - 1e-6) | (q > mhi + 1e-6)
        for name in (c for c in COMPONENTS if c[2] == a):
            v, u = m.component(name, q)
            add(a, q.tolist(), name, v.tolist(), u.tolist(), outside,
                "rad" if name[1] in "ABC" else "mm")
    for name in SQUARENESS:
        v, u = m.scalar(name)
        add(SQUARENESS_PLANE[name], [float("nan")], name, [v], [u], np.zeros(1, bool), "rad")
    return rows


def make_map(table, net, result, machine, degree: int, t_vol, out_dir: Path,
             where: str, basis_kind: str = "legendre", spans: int = 4,
             direct_options=None, reject: bool = False, sigma=None,
             scale_u_ppm: float | None = None, budget=None,
             left_out: list[str] | tuple = ()) -> tuple[dict, dict]:
    """Identify the error map of an adjusted network and write components.csv, model.json,
    volumetric.csv and summary.json into ``out_dir``; returns (summary, model json).

    With ``direct_options`` (a SolveOptions) the map is identified straight from the distances
    of ``net`` (app/errormap/direct.py; ``result`` is not used; ``direct_options.reject``
    snoops blunders there) and stations.csv and residuals.csv of that adjustment are written
    too. ``reject``: ``result`` was adjusted with --reject (its removals go into the summary).
    ``sigma`` (SolveOptions; default ``direct_options``): the instrument noise the map's u
    stems from, and ``scale_u_ppm`` the tracker's stated scale uncertainty, for the summary's
    ``uncertainty_contents`` (app/uncertainty_scope.py). ``budget`` (a
    :class:`app.cli.map_budget.Budget`): the further Type B inputs the plan and machine file
    state — the scales' expansion (the map is corrected to 20 °C), the reflector centring, the
    tracker's MPE — and the readings' sample spread. ``left_out``: the notes of the points
    left out of ``net`` (:func:`app.adjustment.prune.leave_out_thin_points`), first among the
    summary's warnings.

    Raises
    ------
    MapRefused
        When the data cannot support the map (app.errormap.assess); nothing is written.
    """
    import numpy as np

    from app.csvout import write_csv
    from app.errormap.assess import assess, inside, measured_range
    from app.errormap.datum import datum_summary
    from app.errormap.identify import grid
    from app.errormap.io import to_json
    from app.errormap.iso2302 import iso230_2
    from app.errormap.model import AXES, SQUARENESS, Kinematics
    from app.errormap.volumetric import volumetric_with_u
    from app.output import json_safe

    input = where
    t_vol = np.asarray(t_vol, dtype=float)
    commanded, offsets = point_geometry(table, net)
    travel = {a: tuple(machine.travel[a]) for a in AXES}
    for i, a in enumerate(AXES):
        lo, hi = travel[a]
        if commanded[:, i].min() < lo - 1e-6 or commanded[:, i].max() > hi + 1e-6:
            raise InputError(f"points outside the machine's {a} travel {lo}..{hi} mm",
                             path=where)
    kin = Kinematics(tuple(machine.tool_chain), tuple(machine.work_chain), travel,
                     tuple(machine.reference[a] for a in AXES), basis_kind, spans)
    from app.cli.map_budget import Budget, with_thermal

    budget = budget if budget is not None else Budget()
    if scale_u_ppm is None:  # the session's record, else its plan (review 3, finding 10)
        scale_u_ppm = budget.scale.u_ppm
    # the map at 20 °C (app/errormap/thermal.py eq. 2) and the centring term per point
    shift, centring = budget.shift(commanded, kin), budget.centring_mm(offsets, direct_options)
    if direct_options is not None:
        m, correction, sigma_p, result = _identify_direct(kin, net, commanded, offsets, degree,
                                                          direct_options, where, shift)
    else:
        m, correction, sigma_p = _identify_two_step(kin, result, commanded, offsets, degree,
                                                    where, shift, centring)
    sigma = sigma if sigma is not None else direct_options

    def solve(n, plain, shift_mm):
        """The map of network ``n`` as above (``--reject`` off) with the expansion shift."""
        from app.adjustment import NetworkError, adjust

        if direct_options is not None:
            return _identify_direct(kin, n, commanded, offsets, degree, plain, where,
                                    shift_mm)[0]
        if n is net:  # the commanded coordinates moved only: the adjustment is the same
            return _identify_two_step(kin, result, commanded, offsets, degree, where,
                                      shift_mm, centring)[0]
        try:
            return _identify_two_step(kin, adjust(n, plain), commanded, offsets, degree,
                                      where, shift_mm, centring)[0]
        except NetworkError as exc:
            raise InputError(f"scale sensitivity: {exc}", path=where) from None

    thermal_g = None
    if budget.expansion is not None and sigma is not None:  # Type B: the scales' expansion
        m, thermal_g = with_thermal(m, lambda k, o: solve(net, o, budget.shift(commanded, kin,
                                                                              k)),
                                    budget.expansion, sigma)
    scale_g = None
    if scale_u_ppm and sigma is not None:  # Type B: the tracker's scale (app/errormap/scale.py)
        m, scale_g = _with_scale(m, lambda n, o: solve(n, o, shift), net, sigma, scale_u_ppm)
    # direct: a point with fewer than 3 distances has no measured position of its own
    seen = np.all(np.isfinite(correction), axis=1)
    claims = assess(m, commanded[seen], offsets[seen], correction[seen], sigma_p,
                    dict(machine.pitch))
    claims.measured_range = measured_range(commanded)
    if claims.refusal:
        raise MapRefused(f"{where}: map refused: {claims.refusal}")

    out_dir = out_dir or Path(input).parent / f"{Path(input).stem}.map"
    out_dir.mkdir(parents=True, exist_ok=True)
    adjusted = {"sigma0": result.test.sigma0, "covariance_scale": result.covariance_scale,
                "dof": result.test.dof}
    rows = _component_rows(m, claims, travel, machine.pitch)
    with open(out_dir / "components.csv", "w", encoding="utf-8", newline="") as f:
        write_csv(f, [("axis", rows["axis"], "%s"), ("position", np.array(rows["position"]),
                                                        "%.6f"),
                      ("component", rows["component"], "%s"),
                      ("value", rows["value"], "%s"), ("u", rows["u"], "%s"),
                      ("determined", np.array(rows["determined"]), "%d"),
                      ("extrapolated", np.array(rows["extrapolated"]), "%d"),
                      ("unit", rows["unit"], "%s"),
                      ("identifiable", np.array(rows["identifiable"]), "%d")],
                  with_u_note(COMPONENT_COMMENTS, m, adjusted))
    nodes = grid(kin, machine.pitch)
    vol, vol_u = m.error(nodes, t_vol), m.error_u(nodes, t_vol)
    node_outside = ~inside(claims.measured_range, nodes)
    with open(out_dir / "volumetric.csv", "w", encoding="utf-8", newline="") as f:
        write_csv(f, [*[(c, nodes[:, i], "%.4f") for i, c in enumerate("xyz")],
                      *[(c, vol[:, i], PREDICT_FORMAT) for i, c in enumerate(("dx", "dy", "dz"))],
                      ("magnitude", np.linalg.norm(vol, axis=1), PREDICT_FORMAT),
                      ("extrapolated", node_outside.astype(int), "%d"),
                      *[(c, vol_u[:, i], PREDICT_FORMAT) for i, c in enumerate(("ux", "uy",
                                                                                 "uz"))]],
                  with_u_note((f"tool offset: {t_vol[0]:g}, {t_vol[1]:g}, {t_vol[2]:g} mm",
                               "units: x, y, z, dx, dy, dz, magnitude, ux, uy, uz in mm",
                               "error: dx, dy, dz = actual - nominal, mm (the correction is "
                               "its negative); magnitude = |(dx, dy, dz)|",
                               "u: standard uncertainty (1 sigma, k = 1) of dx, dy, dz from "
                               "the map's covariance", U_CONTENTS,
                               "extrapolated: 1 = outside the measured range of an axis"),
                              m, adjusted))
    model = to_json(m, machine.name, dict(machine.pitch), claims)
    from app.machine_state import MachineState, compensation_of, thermal_of

    model["machine_state"] = MachineState(  # findings 3, 4, 20: the state the map describes
        compensation_of(table.metadata.get("compensation")),  # the budget's one record (9)
        thermal_of(budget.expansion, budget.recorded_mean())).as_dict()
    (out_dir / "model.json").write_text(model_text(model), encoding="utf-8")
    frame_free = (correction - (m.error(commanded, offsets, frame=True)
                                - m.error(commanded, offsets)))[seen]
    before = np.linalg.norm(frame_free, axis=1)
    after = np.linalg.norm(m.residual[seen], axis=1)
    magnitude = np.linalg.norm(vol, axis=1)
    region_vol = volumetric_with_u(m, dict(machine.pitch), claims.measured_range, t_vol)
    from app.export_claims import largest_map_u

    u_largest, u_largest_at = largest_map_u(m, dict(machine.pitch), claims.measured_range,
                                            t_vol, region_vol["u_lof_max_um"])
    not_determined = {k: v["reason"] for k, v in claims.components.items()
                      if not v["determined"]}
    warnings = [*left_out, *budget.warnings]  # points left out; the machine temperature's
    if node_outside.any():
        extrapolated_axes = [a for a in AXES if claims.measured_range[a][0] > travel[a][0] + 1e-6
                             or claims.measured_range[a][1] < travel[a][1] - 1e-6]
        warnings.append(
            "extrapolated: the plan measured only " + ", ".join(
                f"{a} {claims.measured_range[a][0]:g}..{claims.measured_range[a][1]:g}"
                for a in extrapolated_axes)
            + " mm of the travel; values outside are marked extrapolated=1 and are not "
            "determined by the data")
    if not_determined:
        warnings.append("not determined: " + ", ".join(not_determined))
    cut: dict[str, set] = {}
    for label in claims.resolution.get("fixed", []):
        name, _, order = label.partition("[")
        cut.setdefault(name[2], set()).add(order.rstrip("]"))
    if cut:
        n = claims.resolution["positions"]
        warnings.append("orders beyond the plan's resolution fixed to 0: " + ", ".join(
            f"{a} {', '.join(sorted(cut[a]))} ({n[a]} positions)" for a in sorted(cut)))
    if not m.residuals_explained:
        warnings.append(f"the residuals exceed the measurement uncertainty (chi2 {m.chi2:.1f} / "
                        f"dof {m.dof}, p = {m.p_value:.2g}): the machine has errors the "
                        "rigid-body model does not describe (thermal, non-rigid), or a higher "
                        "--degree is needed" + (f"; {m.u_statement}" if m.u_statement else ""))
    summary = {
        "input": where, "machine": machine.name, "points": net.n_points,
        "machine_state": model["machine_state"],
        "offsets": len({tuple(o) for o in offsets.round(6).tolist()}),
        "degree": degree, "basis": basis_kind, "parameters": len(m.params),
        "squareness": {s: m.scalar(s)[0] for s in SQUARENESS},
        "squareness_u": {s: m.scalar(s)[1] for s in SQUARENESS},
        "measured_range_mm": {a: list(v) for a, v in claims.measured_range.items()},
        "determined": {k: v["determined"] for k, v in claims.components.items()},
        "not_determined": not_determined,
        "unidentified": m.unidentified(),
        "fixed": m.fixed,
        "fit": {"chi2": m.chi2, "dof": m.dof, "p_value": m.p_value,
                "residuals_explained": m.residuals_explained,
                "covariance_scale": m.cov_scale, "u_statement": m.u_statement,
                "residual_max_mm": m.residual_max_mm, "residual_rms_mm": m.residual_rms_mm,
                "weights": "direct: the distances, with the station unknowns (no point "
                "unknowns)" if direct_options is not None else
                "full covariance of the adjusted points (station correlations)"},
        "volumetric_mm": {
            "measured_max": float(before.max()), "measured_rms": float(np.sqrt(np.mean(
                before**2))), "after_compensation_max": float(after.max()),
            "after_compensation_rms": float(np.sqrt(np.mean(after**2))),
            # the whole grid incl. its extrapolated nodes (labelled as such where shown)
            "grid_max": float(magnitude.max()),
            # the one figure of the measured region (edges and corners included), as the
            # verdict, the exports, compare and history have it (app/errormap/volumetric.py)
            "grid_max_measured_region": region_vol["max_um"] * 1e-3,
            "grid_rms_measured_region": region_vol["rms_um"] * 1e-3,
            # their whole u: with the lack of fit of a rejected model fit (finding 11); the
            # u OF THE MAX (at grid_max_at_mm, along it: the verdict's)
            "grid_u_max_measured_region": region_vol["u_max_um"] * 1e-3,
            # the largest u of the error vector anywhere in the region, in its worst direction
            # (README.txt's "U = 2u up to"; review 3, finding 18) and where
            "grid_u_largest_measured_region": u_largest,
            "grid_u_largest_at_mm": [float(v) for v in u_largest_at],
            "grid_u_rms_measured_region": region_vol["u_rms_um"] * 1e-3,
            # of which the lack of fit (0: the fit passed; absent: not known)
            **({"grid_u_lack_of_fit_max": region_vol["u_lof_max_um"] * 1e-3,
                "grid_u_lack_of_fit_rms": region_vol["u_lof_rms_um"] * 1e-3}
               if region_vol["lack_of_fit"] != "unknown" else {}),
            "grid_max_at_mm": region_vol["at_mm"],
            "grid_extrapolated_nodes": int(node_outside.sum()),
            "grid_tool_offset_mm": t_vol.tolist(),
            # the grid figures are relative to it (datum: the figures no reference moves)
            "grid_reference_mm": dict(zip(AXES, kin.reference, strict=True))},
        # the reference the figures belong to and the datum-free figures (review 4, finding 5)
        "datum": datum_summary(m, dict(machine.pitch), claims.measured_range, t_vol),
        "resolution": claims.resolution,
        "claims": {"bound_mm": claims.bound_mm, "model_max_mm": claims.model_max_mm,
                   "model_u_max_mm": claims.model_u_max_mm,
                   "rigid_max_mm": claims.rigid_max_mm},
        "warnings": warnings,
        "adjustment": {**adjusted, "chi2_passed": result.test.passed,
                       **({"reject": _rejection(result)} if reject and direct_options is None
                          else {})},
        "iso230_2": iso230_2(commanded[seen], frame_free,
                             [i for i, ok in zip(net.point_ids, seen, strict=True) if ok]),
        "files": [str(out_dir / n) for n in ("components.csv", "model.json",
                                             "volumetric.csv", "summary.json")],
    }
    if direct_options is not None:
        summary["direct"] = _write_direct(result, out_dir, int((~seen).sum()),
                                           direct_options.reject)
        summary["files"] += summary["direct"].pop("files")
    from app.uncertainty_scope import uncertainty_contents

    scale_effect = None
    if scale_g is not None:
        import dataclasses

        per_s = np.linalg.norm(dataclasses.replace(m, coef=scale_g).error(nodes, t_vol), axis=1)
        inner = per_s[~node_outside] if (~node_outside).any() else per_s
        scale_effect = {"u_ppm": scale_u_ppm, "propagated": True,
                        "source": budget.scale.source or "given to make_map",
                        "method": "map re-solved with the distances x (1 + 1 ppm); "
                        "C_B = u_s^2 g g^T added to the map's covariance",
                        "volumetric_u_max_mm": float(inner.max() * scale_u_ppm * 1e-6),
                        "slope_per_unit_scale": {c: _slope(m, scale_g, c, kin)
                                                 for c in ("EXX", "EYY", "EZZ")}}
        summary["scale_type_b"] = scale_effect
    terms = budget.summary(m, thermal_g, nodes[~node_outside] if (~node_outside).any()
                           else nodes, t_vol, table, centring is not None, result,
                           direct_options is not None)
    thermal = terms.get("thermal") or {}
    if thermal_g is not None and "volumetric_u_max_mm" in thermal:
        import dataclasses

        # the thermal share in the verdict's own figure: the u of the volumetric max (at its
        # place, in its direction) with the thermal covariance alone
        alone = dataclasses.replace(m, cov=thermal_g @ budget.expansion.cov_k() @ thermal_g.T)
        thermal["verdict_max"] = {
            "u_thermal_mm": volumetric_with_u(alone, dict(machine.pitch), claims.measured_range,
                                              t_vol, lack_of_fit=False)["u_max_um"] * 1e-3,
            "u_mm": region_vol["u_max_um"] * 1e-3, "at_mm": region_vol["at_mm"]}
    summary.update(terms)
    summary["uncertainty_contents"] = uncertainty_contents(
        sigma.sigma_offset if sigma else None, sigma.sigma_ppm if sigma else None,
        summary["fit"], scale_u_ppm, scale_effect, terms, summary["adjustment"])
    from reports.decision import LENGTH_SCALE_TERMS, gaps_text, u_gaps

    gaps = u_gaps(summary)  # review 2, finding 1: what a decision on a length may claim
    summary["decision_rule"] = {
        "rule": "ISO 14253-1, U = 2u; a check of a length (volumetric, EXX, EYY, EZZ) is "
                "proven only when U contains " + " and ".join(n for n, _ in LENGTH_SCALE_TERMS)
                + ", the recorded machine temperature agrees with the readings' air and the "
                "plan's [conditions] (app/temperature_doubt.py), and the tracker's calibration "
                "certificate (number, laboratory, date, due date) is recorded and the run within "
                "its period (app/tracker_calibration.py)",
        "u_complete_for_lengths": not gaps, "missing": gaps,
        "lengths": "decidable" if not gaps else "undecided: " + gaps_text(gaps)}
    summary = json_safe(summary)
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n",
                                          encoding="utf-8")
    return summary, model


def _rejection(result) -> dict:
    """summary.json's account of --reject (app/adjustment/rejection.py)."""
    from app.adjustment.rejection import rejection_summary

    return rejection_summary(result, result.network.n_observations + len(result.rejected))


def _identify_two_step(kin, result, commanded, offsets, degree: int, where: str,
                       shift=None, centring=None):
    """The map fitted to the adjusted points with their full weight: (map, corrections mm,
    largest point 1σ mm). ``shift`` (n, 3) mm is taken off the corrections (the scales'
    expansion, app/errormap/thermal.py eq. 2); ``centring`` (n,) mm, a 1σ position error of
    each point's reflector, is added to the points' covariance (docs/errormap.md)."""
    import numpy as np

    from app.errormap.identify import identify_adjusted

    if not (np.all(np.isfinite(result.correction)) and np.all(np.isfinite(result.cov_points))):
        raise InputError("the adjustment gave non-finite point deviations (check the "
                         "instrument sigmas and the readings)", path=where)
    try:
        m = identify_adjusted(kin, result, commanded, offsets, degree, shift, centring)
    except np.linalg.LinAlgError as exc:
        raise InputError(f"the error map cannot be identified: {exc}", path=where) from None
    var = np.einsum("nii->ni", result.cov_points)
    if centring is not None:
        var = var + (centring**2)[:, None]
    return m, m.measured_error, float(np.sqrt(var).max())


def _identify_direct(kin, net, commanded, offsets, degree: int, options, where: str,
                     shift=None):
    """The map straight from the distances (app/errormap/direct.py): (map, corrections of the
    points trilaterated from the adjusted stations mm (NaN: fewer than 3 distances), their
    largest 1σ mm, the DirectResult). ``shift`` (n, 3) mm: the scales' expansion
    (app/errormap/thermal.py eq. 2), added to the nominal positions."""
    import dataclasses

    import numpy as np

    from app.adjustment import NetworkError
    from app.errormap.direct import identify_direct

    if shift is not None:
        net = dataclasses.replace(net, nominal=net.nominal + shift)
        commanded = commanded + shift

    try:
        d = identify_direct(kin, net, commanded, offsets, degree, options)
    except NetworkError as exc:
        from app.network_refusal import is_hdf5, network_input_error

        raise network_input_error(exc, net, where, is_hdf5(where)) from None
    except np.linalg.LinAlgError as exc:
        raise InputError(f"the error map cannot be identified: {exc}", path=where) from None
    refuse_untestable(d, options.reject, where)
    correction = d.map.measured_error
    var = np.einsum("nii->ni", d.point_cov)
    if not np.isfinite(correction).any():
        raise InputError("no point has 3 distances: nothing to check the map against",
                         path=where)
    return d.map, correction, float(np.sqrt(np.nanmax(var))), d


def _write_direct(d, out_dir: Path, unseen: int, reject: bool) -> dict:
    """stations.csv and residuals.csv of the direct adjustment (the columns of ``volmap
    solve``) and its statistics for the summary."""
    import numpy as np

    from app.adjustment.statistics import flag_test
    from app.csvout import write_csv
    from app.errormap.direct import DATUM
    from app.output import COMMENTS, residuals_columns, stations_columns

    files = []
    for name, cols in (("stations.csv", stations_columns(d)),
                       ("residuals.csv", residuals_columns(d))):
        with open(out_dir / name, "w", encoding="utf-8", newline="") as f:
            write_csv(f, cols, COMMENTS[name])
        files.append(str(out_dir / name))
    return {"method": "direct identification from the distances (app/errormap/direct.py)",
            "datum": DATUM, "iterations": d.iterations, "observations":
            d.network.n_observations, "unknowns": len(d.cov_full),
            "sigma0": d.test.sigma0, "chi2_test": d.test.as_dict(),
            "covariance_scale": d.covariance_scale,
            "flagged_observations": int(d.flagged.sum()),
            "flag_test": flag_test(d.covariance_scale),
            "rejected_observations": len(d.rejected),
            **({"reject": _rejection(d)} if d.rejected or reject else {}),
            "min_redundancy": float(np.min(d.redundancy)),
            "points_without_own_position": unseen,
            "measured_points": "trilaterated from the adjusted stations and dead paths (each "
            "point from its own distances): the measured and after-compensation errors",
            "warnings": list(d.warnings), "files": files}


def _with_scale(m, solve, net, options, scale_u_ppm: float):
    """(map with the tracker scale's Type B covariance added, sensitivity g) — or (m, None)
    with the map unchanged when the re-solved maps differ in their parameters. ``solve(n,
    plain)``: the map of network ``n`` with the options ``plain`` (--reject off)."""
    import dataclasses

    from app.errormap.scale import scale_sensitivity, with_scale_uncertainty

    plain = dataclasses.replace(options, reject=False)
    g = scale_sensitivity(lambda n: solve(n, plain), net)
    if g is None:
        return m, None
    return with_scale_uncertainty(m, g, scale_u_ppm * 1e-6), g


def _slope(m, g, name: str, kin) -> float:
    """Mean slope of component ``name`` over its axis' travel per unit scale (≈ 1 for the
    positioning components EXX, EYY, EZZ: a scale s shows as a slope s)."""
    import dataclasses

    import numpy as np

    lo, hi = kin.travel[name[2]]
    v, _ = dataclasses.replace(m, coef=g).component(name, np.array([lo, hi], float))
    return float((v[1] - v[0]) / (hi - lo))


@click.command("map")
@click.argument("input", type=click.Path(path_type=Path))
@click.option("--machine", "machine_path", default=None, type=click.Path(path_type=Path),
              help="The machine file (chains, travel, pitch, reference); default: the one the "
              "session holds.")
@click.option("--degree", type=integer(2, 12), default=4, show_default=True,
              help="Highest Legendre order of the components.")
@click.option("--basis", "basis_kind", type=click.Choice(["legendre", "bspline"]),
              default="legendre", show_default=True,
              help="Component functions: Legendre polynomials or cubic B-splines.")
@click.option("--spans", type=integer(1, 50), default=4, show_default=True,
              help="B-spline spans over each axis' travel (--basis bspline).")
@click.option("--tool-offset", "tool_offset", default="0,0,0", show_default=True,
              help="Reflector offset for volumetric.csv, mm: X,Y,Z.")
@click.option("--distance", type=click.Choice(["relative", "absolute"]), default=None)
@click.option("--sigma-offset", type=DECIMAL, default=None, callback=sigma_in_range("offset"),
              help="mm (default: plan or 0.0001)")
@click.option("--sigma-ppm", type=DECIMAL, default=None, callback=sigma_in_range("ppm"),
              help="ppm (default: plan or 0.15)")
@click.option("--out", "out_dir", type=click.Path(path_type=Path), default=None,
              help="Output directory (default: INPUT's folder / <name>.map).")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
@click.option("--direct", is_flag=True,
              help="Identify the model straight from the distances (model parameters, "
              "stations and dead paths in one adjustment; no point needs to be solvable on its "
              "own): docs/errormap.md, 'Direct identification'.")
@click.option("--reject", is_flag=True,
              help="Remove flagged blunders (|w| > 3.29, w / sigma0 when the chi2 test rejects "
              "the sigma) one at a time and repeat the adjustment, at most 5 % of the "
              "readings, as `volmap solve --reject`; with --direct in the direct adjustment.")
@click.option("--force", is_flag=True,
              help="Replace an earlier map: the map files in --out and the error map a "
              "session INPUT already holds (/results/map).")
@exclude_option
def map_command(input: Path, machine_path: Path | None, degree: int, basis_kind: str, spans: int,
                tool_offset: str,
                distance: str | None, sigma_offset: float | None, sigma_ppm: float | None,
                out_dir: Path | None, as_json: bool, direct: bool = False, reject: bool = False,
                exclude: tuple[str, ...] = (), force: bool = False) -> None:
    """Identify the ISO 230-1 error map of the machine from INPUT (session or CSV)."""
    import tomllib

    import numpy as np

    from app.adjustment import NetworkError, SolveOptions, adjust
    from app.cli.map_budget import Budget
    from procedures.machine import load_machine

    t_vol = np.array(_floats3(tool_offset, "--tool-offset"))
    guard_folder("--out", out_dir or input.parent / f"{input.stem}.map", MAP_FILES + DIRECT_FILES,
                 [("INPUT", input), ("--machine", machine_path)])  # issue 11 rule 1
    table, plan_text, is_session, stored = load_table(input, exclude)
    machine = load_machine(machine_path) if machine_path is not None else \
        session_machine(input, is_session)
    if machine_path is not None:
        recorded = (stored.machine_name or stored.metadata.get("machine", "")) if is_session \
            else table.metadata.get("machine", "")
        refuse_other_machine(recorded, "the session's record of its machine" if is_session
                             else "its '# machine:' line", machine, machine_path, str(input))
    replaced = refuse_stored_map(input, stored, force)  # after the inputs are found good
    earlier = refuse_earlier_results("--out", out_dir or input.parent / f"{input.stem}.map",
                                     MAP_FILES + DIRECT_FILES, force, "give another --out")
    measure = tomllib.loads(plan_text).get("measure", {}) if plan_text else {}
    mode = distance or table.distance_mode or measure.get("distance", "relative")
    net = table.to_network(relative=mode == "relative")
    options = SolveOptions(
        sigma_offset=sigma_offset if sigma_offset is not None
        else measure.get("sigma_offset_mm", 1e-4),
        sigma_ppm=sigma_ppm if sigma_ppm is not None else measure.get("sigma_ppm", 0.15),
        reject=reject)
    if options.sigma_offset == 0 and options.sigma_ppm == 0:
        raise VolmapError("--sigma-offset and --sigma-ppm are both 0: observations need a sigma")
    result, thin = None, []
    if not direct:
        from app.adjustment.prune import leave_out_thin_points
        from app.network_refusal import network_input_error

        # points seen from too few stations (a stop skipped) are left out, with a note each
        net, thin = leave_out_thin_points(net)
        try:
            result = adjust(net, options)
        except NetworkError as exc:
            raise network_input_error(exc, net, str(input), is_session, thin) from None
        refuse_untestable(result, reject, str(input))
    summary, model = make_map(table, net, result, machine, degree, t_vol,
                              out_dir or input.parent / f"{input.stem}.map", str(input),
                              basis_kind, spans, direct_options=options if direct else None,
                              reject=reject, sigma=options,
                              budget=Budget.of(plan_text, machine, str(input), table.metadata,
                                               table.frame), left_out=thin)
    out_dir = Path(summary["files"][0]).parent
    remove_stale(out_dir, earlier, summary["files"])
    m_fit = summary["fit"]
    if is_session:
        from app.session import write_results

        # the machine file the map was made with, so that the report of a session without
        # one (imported from a table) shows its name and checks its tolerances
        machine_text = (machine_path.read_text(encoding="utf-8") if machine_path is not None
                        else "")
        write_results(input, "map", {"model_json": model_text(model),
                                     **({"machine_toml": machine_text} if machine_text else {})},
                      attrs={"summary_json": json.dumps(summary)})
    if as_json:
        click.echo(json.dumps(summary, indent=2))
    else:
        v = summary["volumetric_mm"]
        sq = summary["squareness"]
        click.echo(f"volmap map: {net.n_points} points, {summary['offsets']} offsets, "
                   f"{summary['parameters']} parameters; squareness EC0Y {sq['EC0Y'] * 1e6:.2f}, "
                   f"EB0Z {sq['EB0Z'] * 1e6:.2f}, EA0Z {sq['EA0Z'] * 1e6:.2f} µrad")
        click.echo(f"  volumetric error at the measured points: max {v['measured_max'] * 1e3:.2f}"
                   f" µm, RMS {v['measured_rms'] * 1e3:.2f} µm; after the modelled "
                   f"compensation: max {v['after_compensation_max'] * 1e3:.2f} µm, RMS "
                   f"{v['after_compensation_rms'] * 1e3:.2f} µm")
        z = summary["datum"]
        ref = ", ".join(f"{a} {r:g}" for a, r in z["reference_mm"].items())
        click.echo(f"  relative to the reference {ref} mm ("
                   + ("inside" if z["reference_inside_measured_region"] else "outside")
                   + f" the measured region): squareness as above, the measured region's max "
                   f"{v['grid_max_measured_region'] * 1e3:.2f} µm; with the best-fit rigid motion"
                   f" over the region removed (any reference): max "
                   f"{z['datum_free_max_mm'] * 1e3:.2f} ± "
                   f"{2 * z['datum_free_u_max_mm'] * 1e3:.2f} µm (U, k = 2), RMS "
                   f"{z['datum_free_rms_mm'] * 1e3:.2f} ± {2 * z['datum_free_u_rms_mm'] * 1e3:.2f}"
                   " µm (U), squareness over the "
                   "region " + ", ".join(f"{s} {z['squareness_region'][s] * 1e6:.2f}"
                                         for s in ("EC0Y", "EB0Z", "EA0Z")) + " µrad")
        if summary["not_determined"]:
            click.echo("  not determined: " + "; ".join(
                f"{k} ({why})" for k, why in summary["not_determined"].items()))
        click.echo(f"  residuals {'within' if m_fit['residuals_explained'] else 'BEYOND'} the "
                   f"measurement uncertainty (chi2 {m_fit['chi2']:.1f} / dof {m_fit['dof']}, "
                   f"p = {m_fit['p_value']:.2g})")
        for w in summary["warnings"]:
            if w.startswith(("extrapolated", "orders beyond", "machine temperature",
                             "one machine temperature", "left out: ", "tracker scale u",
                             "tracker calibration")):
                click.echo(f"  warning: {w}")
        if is_session:
            click.echo(f"  stored in {input} (/results/map" + (f", replacing the earlier map: "
                                                             f"{replaced})" if replaced else ")"))
        if direct:
            d = summary["direct"]
            click.echo(f"  direct: {d['observations']} distances, {d['unknowns']} unknowns, "
                       f"sigma0 {d['sigma0']:.3f} (chi2 test "
                       f"{'passed' if d['chi2_test']['passed'] else 'FAILED'}), "
                       f"{d['flagged_observations']} flagged (|w| > 3.29), "
                       f"{d['iterations']} iterations")
        if reject:
            _echo_rejection(summary["direct"] if direct else summary["adjustment"],
                            summary["direct"]["warnings"] if direct else result.warnings)
        click.echo(f"  written to {out_dir}"
                   + (f" (replacing its {', '.join(earlier)})" if earlier else ""))


def _echo_rejection(part: dict, warnings: list[str]) -> None:
    """The readings --reject removed, one line each, and why it stopped early (if it did)."""
    from app.adjustment.rejection import rejection_line

    r = part["reject"]
    click.echo(f"  --reject: {r['rejected_observations']} removed (cap {r['cap']}, "
               f"{r['flag_test']})")
    for e in r["rejected"]:
        click.echo(f"  {rejection_line(e)}")
    for w in warnings:
        if w.startswith(("--reject stopped", "kept flagged")):
            click.echo(f"  warning: {w}")


def read_positions(path: Path):
    """The commanded positions of ``volmap predict --at``: columns x, y, z (tx, ty, tz optional,
    default 0), mm; other columns ignored.

    Read like the measurement table (app/measurements.py): optional leading ``# key: value``
    lines, a header row, refusals naming file, line and column. Returns a frame with float
    columns x, y, z, tx, ty, tz and ``line`` (the 1-based file line of every row).
    """
    from app.measurements import (
        _read_bytes,
        _split_head,
        check_lengths,
        column_names,
        read_text_cells,
        to_numbers,
    )

    where = str(path)
    raw = _read_bytes(Path(path), where)
    _, _, header_line, header, body = _split_head(raw, where)
    names = column_names(header, ("x", "y", "z"), where, header_line)
    frame = read_text_cells(body, names, header_line, where)
    for c in ("x", "y", "z", "tx", "ty", "tz"):
        if c in names:
            frame[c] = to_numbers(frame, c, False, where)
            check_lengths(frame, c, where)
        else:
            frame[c] = 0.0
    return frame


PREDICT_COMMENTS = (
    "units: x, y, z, tx, ty, tz, dx, dy, dz, ux, uy, uz in mm",
    "error: dx, dy, dz = actual - nominal (modelled) at the commanded x, y, z with tool offset "
    "tx, ty, tz (correction = -error)",
    "u: standard uncertainty (1 sigma, k = 1) of dx, dy, dz from the map's covariance "
    "(measurement frame removed)",
    U_CONTENTS,
    "extrapolated: 1 = outside the measured range (--extrapolate)",
)


@click.command("predict")
@click.argument("model_path", metavar="MODEL-or-SESSION", type=click.Path(path_type=Path))
@click.option("--at", "at", required=True, type=click.Path(path_type=Path),
              help="CSV with columns x, y, z (optional tx, ty, tz), mm.")
@click.option("--out", "out", type=click.Path(path_type=Path), default=None,
              help="Output CSV (default: standard output).")
@click.option("--extrapolate", is_flag=True,
              help="Allow positions outside the measured range (marked extrapolated=1).")
@click.option("--force", is_flag=True, help="Replace an existing --out file (never an input).")
@click.option("--allow-undetermined", "allow_undetermined", is_flag=True,
              help="Predict from a map with components it does not determine (the CSV's "
              "header then names them); refused otherwise, as export refuses.")
def predict_command(model_path: Path, at: Path, out: Path | None, extrapolate: bool,
                    force: bool, allow_undetermined: bool = False) -> None:
    """The modelled error (actual - nominal, mm) and its 1-sigma at commanded positions.

    Positions outside the range the map was measured over are refused unless --extrapolate.
    A map that does not determine some of its components is refused unless
    --allow-undetermined.
    """
    import io

    import numpy as np

    from app.compensation import load_map
    from app.csvout import write_csv

    guard_outputs([("--out", out)], [("MODEL", model_path), ("--at", at)], force=force)
    m, data = load_map(model_path)  # a model.json, or the map a session holds (like export)
    from app.export_claims import OVERRIDE_FLAG, OVERRIDE_NOTE, undetermined

    # review 3, finding 6: the predicted error rests on every component, as a grid export's
    bad = undetermined(data, "grid", {})
    if bad and not allow_undetermined:
        first = next(iter(bad))
        raise InputError(f"the predicted error would rest on {', '.join(bad)}, which the error "
                         f"map does not determine ({first}: {bad[first]}); nothing written. "
                         f"Measure what determines them, or predict anyway with {OVERRIDE_FLAG} "
                         "(the CSV's header then says so)", str(model_path))
    frame = read_positions(check_input(at, "--at"))
    values = {c: frame[c].to_numpy(float) for c in ("x", "y", "z", "tx", "ty", "tz")}
    lines = frame["line"].to_numpy(int)
    p = np.column_stack([values["x"], values["y"], values["z"]])
    t = np.column_stack([values["tx"], values["ty"], values["tz"]])
    for i, a in enumerate("XYZ"):
        lo, hi = m.kinematics.travel[a]
        outside = np.flatnonzero((p[:, i] < lo) | (p[:, i] > hi))
        if len(outside):
            raise InputError(f"{p[outside[0], i]:g} mm is outside the {a} travel {lo}..{hi}",
                             path=str(at), line=int(lines[outside[0]]), column="xyz"[i])
    measured = data.get("measured_range_mm") or {a: list(m.kinematics.travel[a]) for a in "XYZ"}
    beyond = np.zeros(len(p), bool)
    for i, a in enumerate("XYZ"):
        lo, hi = measured[a]
        outside = (p[:, i] < lo - 1e-6) | (p[:, i] > hi + 1e-6)
        if outside.any() and not extrapolate:
            j = int(np.flatnonzero(outside)[0])
            raise InputError(f"{p[j, i]:g} mm is outside the measured {a} range {lo:g}..{hi:g}: "
                             "the map there is an extrapolation (--extrapolate to allow it)",
                             path=str(at), line=int(lines[j]), column="xyz"[i])
        beyond |= outside
    dp, u = m.error(p, t), m.error_u(p, t)
    cols = [*[(c, values[c], "%.6f") for c in ("x", "y", "z", "tx", "ty", "tz")],
            *[(c, dp[:, i], PREDICT_FORMAT) for i, c in enumerate(("dx", "dy", "dz"))],
            *[(c, u[:, i], PREDICT_FORMAT) for i, c in enumerate(("ux", "uy", "uz"))],
            ("extrapolated", beyond.astype(int), "%d")]
    comments = with_u_note(PREDICT_COMMENTS, m)
    if bad:  # --allow-undetermined
        comments = (*comments, OVERRIDE_NOTE.format(names=", ".join(bad)).replace(
            "EXPORTED", "PREDICTED").replace("WRITTEN", "GIVEN"))
    if out is None:
        buf = io.StringIO()
        write_csv(buf, cols, comments)
        click.echo(buf.getvalue(), nl=False)
    else:
        import os

        from app.output import stage_file

        try:  # a temporary file renamed into place: a failed write leaves no partial --out
            os.replace(stage_file(out.parent, lambda f: write_csv(f, cols, comments)), out)
        except OSError as exc:
            raise InputError(f"cannot write the file ({exc.strerror or exc})",
                             path=str(out)) from None
