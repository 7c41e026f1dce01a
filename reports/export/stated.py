"""What ``volmap export`` and the report state for the 1-D table formats, warnings included.

One function, :func:`stated`, gives both the same residual, notes and warnings, so that the
report's "Compensation tables" section and the command's output cannot disagree:

- the residual: the fit's (reports/export/tables.py) for LinuxCNC, SINUMERIK and HEIDENHAIN,
  whose written tables are the fitted node values; for FANUC the one of PITCH.TXT as the
  control applies it (reports/export/fanuc.py: the rounded sums at its own compensation
  points, which need not be the fit's nodes);
- warnings: the LinuxCNC trim at the home position (linuxcnc.home_trim_warning), a reference
  position outside the measured range (:func:`reference_warnings`), for SINUMERIK and
  HEIDENHAIN tables not zero at the reference position (:func:`reference_value_warnings`),
  and, for SINUMERIK, HEIDENHAIN and FANUC, the assumed sign with what the tables would leave
  with the opposite one (reports/export/sign.py, review 2 finding 8).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from reports.export.base import AXES, CompensationInput
from reports.export.sign import node_check, opposite_residual, sign_warning, table_described


@dataclass(frozen=True)
class ExportWarning:
    """A warning of an export: ``text`` the full line (``warning: …``, what the command prints
    and the files hold), ``short`` the gist for a table cell of the report."""

    text: str
    short: str

    def __str__(self) -> str:
        return self.text


def _outside(value: float, rng: tuple[float, float]) -> bool:
    return not rng[0] - 1e-9 <= value <= rng[1] + 1e-9


def _where(values: Mapping[str, float], rng, axes) -> str:
    return ", ".join(f"{a} {values[a]:g} (measured {rng[a][0]:g}..{rng[a][1]:g})"
                     for a in axes) + " mm"


def reference_warnings(inp: CompensationInput, fmt: str,
                       fanuc_reference: Mapping[str, float] | None = None,
                       pinned_at: Mapping[str, float] | None = None) -> list[ExportWarning]:
    """Warnings (one line each) for reference positions outside the map's measured range.

    - The map is zero at its reference position (every component, by definition): outside the
      measured range on an axis that zero is extrapolated, so every value the tables hold on
      that axis is relative to an extrapolated value.
    - FANUC (``fanuc_reference``: its reference position per axis, mm): the compensation is
      zero at the reference position, so outside the measured range the tables go to 0 there
      over travel the map does not measure (reports/export/tables.py, (3)).
    - SINUMERIK (``pinned_at``: ``reference_point``, mm): likewise for its tables, zero at the
      axes' reference points.
    """
    rng = inp.measured_range
    if not rng:
        return []
    out = []
    ref = inp.reference or {}
    outside = [a for a in AXES if a in ref and a in rng and _outside(ref[a], rng[a])]
    if outside:
        out.append(ExportWarning(
                   "warning: the map is zero at its reference position "
                   + ", ".join(f"{a} = {ref[a]:g} mm (measured {rng[a][0]:g}..{rng[a][1]:g} mm)"
                               for a in outside)
                   + ", outside the measured range: the map extrapolates there, so the "
                   f"--format {fmt} tables are relative to an extrapolated zero on "
                   + ", ".join(outside) + "; measure a range that includes the reference "
                   "position, or put the machine file's [kinematics] reference inside the "
                   "measured range and map again",
                   "the map's reference position lies outside the measured range: "
                   + _where(ref, rng, outside)))
    if fanuc_reference:
        pinned = [a for a in AXES if a in rng and _outside(fanuc_reference[a], rng[a])]
        if pinned:
            out.append(ExportWarning(
                       "warning: FANUC's compensation is zero at its reference position "
                       + ", ".join(f"{a} = {fanuc_reference[a]:g} mm (measured "
                                   f"{rng[a][0]:g}..{rng[a][1]:g} mm)" for a in pinned)
                       + ", outside the measured range: between the measured edge and "
                       "there the tables go from their value at the edge to 0 ('to zero' "
                       "nodes), on travel the map does not measure (or, fitted over a "
                       "volume that reaches it, to the model's extrapolation); give the "
                       "machine's reference position "
                       "(--set reference_position=X=...,Y=...,Z=...) and measure a range "
                       "that includes it",
                       "FANUC's zero, its reference position, lies outside the measured "
                       "range: " + _where(fanuc_reference, rng, pinned)))
    if pinned_at:
        far = [a for a in AXES if a in rng and a in pinned_at
               and _outside(pinned_at[a], rng[a])]
        if far:
            out.append(ExportWarning(
                "warning: the SINUMERIK tables are pinned to zero at the reference points "
                + ", ".join(f"{a} = {pinned_at[a]:g} mm (measured {rng[a][0]:g}.."
                            f"{rng[a][1]:g} mm)" for a in far)
                + ", outside the measured range: between the measured edge and there the "
                "tables go from their value at the edge to 0 ('to zero' nodes), on travel "
                "the map does not measure; measure a range that includes the reference "
                "points",
                "pinned to zero at reference points outside the measured range: "
                + _where(pinned_at, rng, far)))
    return out


#: Above this |table value| at the map's reference position, mm, the SINUMERIK and HEIDENHAIN
#: exports warn (as LinuxCNC's home_trim_limit: 1 µm).
REFERENCE_VALUE_LIMIT_MM = 0.001


def reference_value_warnings(inp: CompensationInput, fit, fmt: str,
                             limit: float = REFERENCE_VALUE_LIMIT_MM,
                             at: Mapping[str, float] | None = None) -> list[ExportWarning]:
    """One warning when a table of ``fit`` (reports/export/tables.TableFit, errors in mm) is
    not zero at the map's reference position (clipped into the travel), beyond ``limit`` mm.

    docs/export-sinumerik.md asks the engineer to make the map's reference the axes'
    reference points, where the K3 manual recommends a compensation value of zero (MSEC
    becomes active once the axis is referenced, and steps it by the value there); the map's
    components are zero there, the least-squares tables are not (review 2, finding 9: the
    demo's X -3.68, Y +5.66, Z -2.86 um). ``at`` (SINUMERIK ``reference_point``): the
    reference points the tables are pinned to, checked there instead (axes not given: the
    map's reference)."""
    from reports.export.tables import table_sum

    ref = {a: min(max(float((inp.reference or {}).get(a, 0.0)), inp.travel[a][0]),
                  inp.travel[a][1]) for a in AXES}
    ref.update(at or {})
    where_word = "the reference points" if at else "the map's reference position"
    # + 0.0: a work-chain table's -1 · 0 is written +0.00, not -0.00 (the sum starts at +0.0)
    own = {a: float(np.interp(ref[a], fit.positions[a], fit.table(a, a))) + 0.0 for a in AXES}
    total = table_sum(fit.tables, fit.positions, np.array([[ref[a] for a in AXES]]))[0]
    if max(max(abs(v) for v in own.values()), float(np.max(np.abs(total)))) <= limit:
        return []
    where = ", ".join(f"{a} {ref[a]:g}" for a in AXES)
    values = ", ".join(f"{a} {own[a] * 1e3:+.2f}" for a in AXES)
    cross = any(i != o for i, o in fit.tables)
    together = (" (all tables acting on the axis, the cross tables at the reference too: "
                + ", ".join(f"{a} {total[k] * 1e3:+.2f}" for k, a in enumerate(AXES))
                + " um)") if cross else ""
    table = {"sinumerik": "leadscrew (MSEC) tables", "heidenhain": "tables of each axis's own "
             "column"}.get(fmt, "positioning tables")
    lines_hint = ("; --tables lines --extrapolation model writes the components, zero there"
                  if fit.method == "lsq" else "")
    return [ExportWarning(
        f"warning: the {table} are not zero at {where_word} ({where} mm): "
        f"{values} um{together}; a control that activates the compensation once an axis is "
        "referenced steps the axis by that much there (SINUMERIK K3 recommends zero at the "
        "reference point): with the map's reference at the axes' reference points, the "
        "least-squares tables hold the error over the measured range, not zero at the "
        f"reference{lines_hint}; --set reference_point=X=...,Y=...,Z=... pins the SINUMERIK "
        "tables to zero there (docs/export-tables.md)",
        f"not zero at the reference position ({where} mm): {values} um")]


def stated_isg(inp: CompensationInput, extrapolation: str = "hold") -> dict:
    """What ``volmap export --format isg`` states (review 3, finding 12): what its files hold
    beyond the measured range (reports/export/isg.extent_lines), what the error list leaves
    of the map's error e over the measured range as the kernel evaluates it
    (reports/export/isg.kernel_error of the very text written: |e − ê|, the interpolation
    between the records and the files' decimals) and, its sign being assumed, what it would
    leave with the opposite one (|e + ê|, eq. 1 of reports/export/sign.py: about 2|e|), both
    on the grid of the 1-D tables' stated residual (reports/export/tables.residual).

    Returns
    -------
    dict
        ``lines`` (the extent lines, then the residual line), ``warnings`` (the sign's),
        ``after`` and ``opposite`` ((RMS, max) mm), ``before`` (|e|: RMS, max mm, as the 1-D
        tables state it: reports/export/tables.before_tables).
    """
    from reports.export.isg import extent_lines, isg_csv_text, kernel_error
    from reports.export.tables import before_tables, fit_volume, residual

    text, _records = isg_csv_text(inp, extrapolation)
    described = kernel_error(inp, text)
    volume, t = fit_volume(inp), np.asarray(inp.tool_offset, dtype=float)
    whole = before_tables(inp, volume, t)  # the 1-D tables' "volumetric error" (the verdict's)
    before = (float(whole["rms"]), float(whole["max"]))
    after = residual(inp, volume, t, lambda p: described(p, t))
    opposite = residual(inp, volume, t, lambda p: -described(p, t))
    where = ", ".join(f"{a} {lo:g}..{hi:g}" for a, (lo, hi) in volume.items())
    line = (f"error list over {where} mm (tool offset {t[0]:g}, {t[1]:g}, {t[2]:g} mm), as the "
            "kernel evaluates it (GRID: linear between the records; DESIGN.md's kinematic "
            f"model): volumetric error RMS {before[0] * 1e3:.2f} um, max {before[1] * 1e3:.2f} "
            f"um; left by the tables: RMS {after[0] * 1e3:.2f} um, max {after[1] * 1e3:.2f} um")
    return {"lines": [*extent_lines(inp, extrapolation), line],
            "warnings": [sign_warning("isg", after, opposite)],
            "before": before, "after": after, "opposite": opposite}


def stated(inp: CompensationInput, fmt: str, options: Mapping | None = None) -> dict:
    """What ``volmap export --format fmt`` states with the writer ``options``.

    Returns
    -------
    dict
        ``fit``: the TableFit whose residual is stated (FANUC: that of PITCH.TXT as the control
        applies it); ``lines``: what the command prints, its summary line first (and, for
        LinuxCNC, what squareness leaves); ``warnings``: ExportWarning (text ``warning: …``),
        for SINUMERIK, HEIDENHAIN and FANUC the assumed sign's with what the tables would leave
        with the opposite one (reports/export/sign.py); ``check``: the one-node test's lines
        (README.txt); ``opposite``: (RMS, max) mm with the opposite sign (not LinuxCNC, whose
        sign is sourced); ``backlash`` (LinuxCNC): {axis: mm} or None.

    Raises
    ------
    ExportError
        ``fmt`` writes no 1-D tables, or the options are refused by the writer's checks.
    """
    from reports.export.tables import describe, export_fit

    o = dict(options or {})
    if fmt == "linuxcnc":
        from reports.export.linuxcnc import plan_linuxcnc

        plan = plan_linuxcnc(inp, **o)
        # the one-node test compares the COMP_FILE in place with it removed, when the INI's
        # BACKLASH (= the b the tables carry) applies again: the move is the trim less b/2
        lash = plan["backlash"] or {}
        trims = {(a, a): f - 0.5 * lash.get(a, 0.0) for a, (_n, f, _r) in plan["trims"].items()}
        nodes = {a: n for a, (n, _f, _r) in plan["trims"].items()}
        from reports.export.tables import table_sum

        check = node_check(inp, fmt, lambda p: -table_sum(trims, nodes, p), trims, nodes)
        unstated = [] if plan["backlash"] is not None else [ExportWarning(
            "warning: the joints' backlash is not stated: LinuxCNC ignores [JOINT_n] BACKLASH "
            "while a COMP_FILE is loaded, and volmap export refuses to write these tables "
            "until it is (--set backlash=X=...,Y=...,Z=... or 0, or backlash in the machine "
            "file's [compensation.linuxcnc]; docs/export-linuxcnc.md)",
            "backlash not stated: volmap export refuses until it is")]
        return {"fit": plan["fit"], "lines": plan["notes"],
                "warnings": [*plan["warnings"], *unstated], "check": check,
                "backlash": plan["backlash"]}
    if fmt == "fanuc":
        from reports.export.fanuc import applied_compensation, plan_fanuc

        plan = plan_fanuc(inp, **o)
        axes, unit = plan["axes"], plan["detection_unit"]

        def compensation(p: np.ndarray) -> np.ndarray:  # what the control adds, mm
            return np.stack([applied_compensation(axes[a], unit, p[:, i])
                             for i, a in enumerate(AXES)], axis=1)

        fit = plan["applied"]
        flipped = opposite_residual(inp, fit, compensation)  # (1): +compensation described
        points = {(a, a): axes[a].correction for a in AXES}
        check = node_check(inp, fmt, lambda p: -compensation(p), points,
                           {a: axes[a].boundaries for a in AXES})
        return {"fit": fit,
                "lines": [fit.summary(), *plan["describe"][1:], plan["between"]],
                "warnings": [*plan["warnings"],
                             sign_warning(fmt, (fit.rms_after, fit.max_after), flipped)],
                "check": check, "opposite": flipped}
    pin = None
    if fmt == "sinumerik":
        from reports.export.sinumerik import pinned_reference

        pin = pinned_reference(inp, o.get("reference_point"), o.get("squareness", "merge"))
        o["reference_point"] = pin
    fit = export_fit(inp, fmt, o)
    square = o.get("squareness", "merge")
    flipped = opposite_residual(inp, fit, table_described(inp, fit, fmt, square, flip=True))
    check = node_check(inp, fmt, table_described(inp, fit, fmt, square, assumed_only=True),
                       fit.tables, fit.positions)
    return {"fit": fit, "lines": [fit.summary(), *describe(inp, o.get("tables", "lsq"),
                                                           o.get("extrapolation", "hold"),
                                                           o.get("volume"), pin)[1:]],
            "warnings": [*reference_warnings(inp, fmt, pinned_at=pin),
                         *reference_value_warnings(inp, fit, fmt, at=pin),
                         sign_warning(fmt, (fit.rms_after, fit.max_after), flipped)],
            "check": check, "opposite": flipped}
