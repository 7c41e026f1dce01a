"""LinuxCNC: per-joint screw-error COMP_FILE tables, the INI snippet and matrixkins parameters.

What LinuxCNC does with these files (source: ``src/emc/ini/inijoint.cc``,
``src/emc/motion/usrmotintf.cc`` ``usrmotLoadComp``, ``src/emc/motion/command.c``
``EMCMOT_SET_JOINT_COMP``, ``src/emc/motion/control.c`` ``compute_screw_comp`` and
``src/hal/components/matrixkins.comp``; the details are in docs/export-linuxcnc.md):

- ``[JOINT_n]COMP_FILE`` is read line by line with ``sscanf("%lf %lf %lf")``; reading stops at the
  first line that does not start with three numbers (a comment, a header, an empty line).
- ``COMP_FILE_TYPE = 1``: the numbers are ``nominal forward_trim reverse_trim``; the trim is added
  to the joint's commanded position (``motor_pos_cmd = pos_cmd + trim``) and subtracted from the
  feedback, so the trim is the CORRECTION, −error. (Type 0 holds the actual positions instead:
  trim = nominal − actual.)
- The motion module refuses (with an error message, skipping the entry) a nominal that does not
  increase and any entry beyond ``EMCMOT_COMP_SIZE`` = 256 per joint.
- Between entries the trim is interpolated linearly; outside the table the end value holds.
  Forward trim while the joint's commanded velocity is positive, reverse while negative.
- With a COMP_FILE loaded, ``[JOINT_n] BACKLASH`` is ignored: ``compute_screw_comp`` uses
  ``0.5 * joint->backlash`` only in its branch for a joint without comp entries ("no
  compensation data, just use +/- 1/2 of backlash"; the INI documentation, ini-config.adoc:
  "If a COMP_FILE is specified for a joint BACKLASH is not used"). The tables therefore carry
  the joint's backlash, ``forward = trim + b/2``, ``reverse = trim − b/2`` (the same rule: the
  source's own comment says a one-entry table of ±b/2 gives exactly that branch's result).
- matrixkins: ``joint = C · (x, y, z)`` with the nine HAL parameters ``matrixkins.C_xx`` …
  ``matrixkins.C_zz`` (identity by default).

volmap writes the whole positioning correction of each axis (its scale included) into its
table. The default kinematics is ``trivkins`` (LinuxCNC 2.9, the stable line): the tables load
and correct positioning, and squareness is NOT compensated — the INI snippet and
:func:`squareness_notes` say how many µm that leaves over the travel. A matrix kinematics,
``joint = C·p``, also carries squareness (and, with ``scale="matrix"``, the linear scale), never
the same error twice: ``kinematics="volmapkins"`` (LinuxCNC 2.9 and later: volmap ships the
module's source, reports/export/linuxcnc_kins.py, built by the user with halcompile) or
``"matrixkins"`` (LinuxCNC 2.10 and later only: 2.9 has no matrixkins and does not start with
it).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from reports.export.base import (
    AXES,
    POSITIONING,
    CompensationInput,
    ExportError,
    comment_text,
    override_note,
    state_notes,
)

#: Entries per joint table the motion module accepts (``EMCMOT_COMP_SIZE`` in motion.h).
EMCMOT_COMP_SIZE = 256
#: Joints LinuxCNC supports (``EMCMOT_MAX_JOINTS``).
EMCMOT_MAX_JOINTS = 16
#: volmap's own sanity limit on a trim or a matrix term's effect, mm: a correction this large
#: means a unit mix-up or a bad fit, not a machine to compensate. LinuxCNC has no such limit.
MAX_TRIM_MM = 1.0
#: Above this |trim| at the home position, mm, the export warns: LinuxCNC applies no trim until
#: a joint first moves, so the first move after start-up steps the joint by the trim there.
HOME_TRIM_LIMIT_MM = 0.001
DEFAULT_JOINTS: dict[str, int] = {"X": 0, "Y": 1, "Z": 2}
INI_NAME = "ini-snippet.ini"
HAL_NAME = "matrixkins.hal"
MATRIX_NAMES = (("C_xx", "C_xy", "C_xz"), ("C_yx", "C_yy", "C_yz"), ("C_zx", "C_zy", "C_zz"))
#: The kinematics volmap can write for: trivkins (2.9 and later, the default), volmapkins
#: (2.9 and later, built by the user with halcompile: reports/export/linuxcnc_kins.py),
#: matrixkins (2.10 and later).
KINEMATICS = ("trivkins", "volmapkins", "matrixkins")
#: Kinematics with a matrix C (joint = C·p) and what they need.
MATRIX_KINS = {"matrixkins": "LinuxCNC 2.10 and later only: 2.9 has no matrixkins and does "
                             "not start with it.",
               "volmapkins": "LinuxCNC 2.9 and later; build and install the module once: "
                             "sudo halcompile --install volmapkins.comp (linuxcnc-uspace-dev)."}
SCALES = ("table", "matrix")
DEFAULT_KINEMATICS = "trivkins"
DEFAULT_SCALE = "table"


def hal_file_name(kinematics: str) -> str:
    """The HAL file with the matrix parameters: ``matrixkins.hal`` / ``volmapkins.hal``."""
    return f"{kinematics}.hal"


def comp_file_name(axis: str) -> str:
    """The COMP_FILE written for ``axis``: ``x-comp.txt`` etc."""
    return f"{axis.lower()}-comp.txt"


def write_linuxcnc(
    inp: CompensationInput,
    out_dir: str | Path,
    *,
    joints: Mapping[str, int] | None = None,
    scale: str = DEFAULT_SCALE,
    kinematics: str = DEFAULT_KINEMATICS,
    reverse: Mapping[str, Sequence[float]] | None = None,
    max_trim: float = MAX_TRIM_MM,
    tables: str = "lsq",
    extrapolation: str = "hold",
    volume=None,
    home: float | Mapping[str, float] | None = None,
    home_trim_limit: float = HOME_TRIM_LIMIT_MM,
    backlash: float | Mapping[str, float] | None = None,
) -> list[Path]:
    """Write the LinuxCNC compensation set for ``inp`` into ``out_dir``.

    Files: ``x-comp.txt``, ``y-comp.txt``, ``z-comp.txt`` (COMP_FILE_TYPE 1: ``nominal
    forward_trim reverse_trim`` per line, mm, nothing else), ``ini-snippet.ini`` (``[JOINT_n]``
    COMP_FILE / COMP_FILE_TYPE, with a matrix kinematics ``[KINS]`` and ``[HAL]`` lines) and,
    with matrixkins or volmapkins, ``matrixkins.hal`` / ``volmapkins.hal`` (``setp …C_..``
    lines); with volmapkins also ``volmapkins.comp``, the module's source.

    Parameters
    ----------
    inp : CompensationInput
        The error map; component values are errors (mm, rad).
    out_dir : path
        Created if missing. Nothing is written unless every check passes.
    joints : mapping of {"X", "Y", "Z"} to int, optional
        Joint number of each axis (default X→0, Y→1, Z→2). matrixkins needs exactly that.
    scale : {"table", "matrix"}
        Where the linear scale error of each axis goes. ``"table"`` (default): the tables hold
        the full positioning correction (trim = −EXX for a tool-chain axis) and the matrix
        diagonal stays 1, so the tables work even without matrixkins. ``"matrix"``: the
        least-squares slope of the positioning error goes into C_xx, C_yy, C_zz and the tables
        hold the rest.
    kinematics : {"trivkins", "matrixkins"}
        ``"trivkins"`` (default; LinuxCNC 2.9 and later) writes no matrix: squareness is then
        not compensated, and the INI snippet says what it leaves (:func:`squareness_notes`).
        ``"matrixkins"`` (LinuxCNC 2.10 and later) also writes ``matrixkins.hal``;
        ``"volmapkins"`` (LinuxCNC 2.9 and later, the module built with halcompile) writes
        ``volmapkins.hal`` and ``volmapkins.comp``.
    reverse : mapping of axis to sequence of float, optional
        Positioning error (EXX, …, mm) when the axis approaches in the negative direction, at
        :meth:`CompensationInput.positions`; default: the same as forward.
    max_trim : float
        Largest |trim| accepted, mm (volmap's sanity limit, not LinuxCNC's).
    tables, extrapolation, volume
        ``tables="lsq"`` (default): the positioning tables that leave the least volumetric
        error over the fit volume (reports/export/tables.py: the measured range, edge values
        held beyond it, unless ``extrapolation="model"`` or ``volume``); ``"lines"``: the
        positioning components EXX, EYY, EZZ.
    home : float or mapping of axis to float, optional
        The joints' position after homing ([JOINT_n]HOME), mm; default the map's reference
        position (where ``tables="lines"`` is zero), else 0, clipped into the travel.
    home_trim_limit : float
        Above this |trim| at ``home``, mm, the INI snippet and the command warn (LinuxCNC
        applies no trim until a joint first moves: :func:`home_trim_warning`).
    backlash : float or mapping of axis to float, optional
        The joints' backlash, mm (``[JOINT_n] BACKLASH`` in effect when the map was measured;
        one number for every axis, or X, Y and Z): LinuxCNC ignores BACKLASH once a COMP_FILE
        is loaded, so the tables carry it, forward trim + b/2, reverse trim − b/2
        (:func:`backlash_of`). None: not stated — the tables carry none (reverse = forward)
        and the INI snippet says so; ``volmap export`` refuses to write until it is stated.

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    ExportError
        More than 256 points on an axis, a value that is not finite, a trim beyond
        ``max_trim``, a bad joint mapping or option.
    """
    plan = plan_linuxcnc(inp, joints=joints, scale=scale, kinematics=kinematics,
                         reverse=reverse, max_trim=max_trim, tables=tables,
                         extrapolation=extrapolation, volume=volume, home=home,
                         home_trim_limit=home_trim_limit, backlash=backlash)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for axis, table in plan["tables"].items():
        path = out / comp_file_name(axis)
        path.write_text(table, encoding="ascii", newline="\n")
        written.append(path)
    ini = out / INI_NAME
    ini.write_text(plan["ini"], encoding="utf-8", newline="\n")
    written.append(ini)
    if plan["hal"] is not None:
        hal = out / hal_file_name(kinematics)
        hal.write_text(plan["hal"], encoding="utf-8", newline="\n")
        written.append(hal)
    if kinematics == "volmapkins":
        from reports.export.linuxcnc_kins import COMP_NAME, VOLMAPKINS_COMP

        source = out / COMP_NAME
        source.write_text(VOLMAPKINS_COMP, encoding="ascii", newline="\n")
        written.append(source)
    return written


def plan_linuxcnc(
    inp: CompensationInput,
    *,
    joints: Mapping[str, int] | None = None,
    scale: str = DEFAULT_SCALE,
    kinematics: str = DEFAULT_KINEMATICS,
    reverse: Mapping[str, Sequence[float]] | None = None,
    max_trim: float = MAX_TRIM_MM,
    tables: str = "lsq",
    extrapolation: str = "hold",
    volume=None,
    home: float | Mapping[str, float] | None = None,
    home_trim_limit: float = HOME_TRIM_LIMIT_MM,
    backlash: float | Mapping[str, float] | None = None,
) -> dict:
    """Everything :func:`write_linuxcnc` writes, as text, after every check (no files).

    Returns
    -------
    dict
        ``tables`` {axis: COMP_FILE text}, ``ini`` text, ``hal`` text or None, ``matrix``
        (3, 3) C, ``trims`` {axis: (nominal, forward, reverse) arrays}, ``scale`` {axis: slope},
        ``notes`` (the INI snippet's comment lines, the warnings after them), ``fit`` the
        TableFit, ``home`` {axis: mm}, ``home_trims`` {axis: (forward, reverse) trim at home,
        mm}, ``warnings`` (reports/export/stated.ExportWarning), ``backlash`` {axis: mm} or
        None (not stated).
    """
    if scale not in SCALES:
        raise ExportError(f"scale must be 'table' or 'matrix', not {scale!r}")
    if kinematics not in KINEMATICS:
        raise ExportError(f"kinematics must be one of {', '.join(KINEMATICS)}, not "
                          f"{kinematics!r}")
    if kinematics == "trivkins" and scale == "matrix":
        raise ExportError("scale='matrix' needs kinematics='volmapkins' or 'matrixkins' (trivkins "
                          "has no matrix)")
    if not (math.isfinite(max_trim) and max_trim > 0):
        raise ExportError(f"max_trim must be a positive number of mm, not {max_trim!r}")
    if not (math.isfinite(home_trim_limit) and home_trim_limit >= 0):
        raise ExportError(f"home_trim_limit must be a number of mm >= 0, not "
                          f"{home_trim_limit!r}")
    homes = _home(inp, home)
    lash = backlash_of(backlash)
    joint_of = _joint_map(joints, kinematics)
    reverse = dict(reverse or {})
    for key in reverse:
        if key not in AXES:
            raise ExportError(f"reverse: unknown axis {key!r} (X, Y, Z)")

    from reports.export.tables import describe, export_fit

    # what needs no fit is refused before it (the fit takes seconds at a fine pitch): the
    # number of points, the components, the reverse tables, the nominals as written
    components: dict[str, np.ndarray] = {}
    for axis in AXES:
        nominal = inp.positions(axis)
        if nominal.size > EMCMOT_COMP_SIZE:
            lo, hi = inp.travel[axis]
            coarsest = (hi - lo) / (EMCMOT_COMP_SIZE - 1)
            raise ExportError(
                f"axis {axis}: {nominal.size} compensation points (pitch {inp.pitch[axis]:g} mm "
                f"over {lo:g} … {hi:g} mm); LinuxCNC accepts at most {EMCMOT_COMP_SIZE} per joint "
                f"(EMCMOT_COMP_SIZE): use a pitch of at least {coarsest:g} mm")
        components[axis] = _chain_sign(inp, axis) * _sampled(inp, POSITIONING[axis], nominal)
        if axis in reverse:
            rev = np.asarray(reverse[axis], dtype=float)
            if rev.shape != nominal.shape:
                raise ExportError(f"reverse.{axis}: needs {nominal.size} values (one per table "
                                  f"position), got {rev.size}")
            _check_finite(rev, f"reverse.{axis}", nominal)
        _table_text(axis, nominal, np.zeros_like(nominal), np.zeros_like(nominal))
    fit = export_fit(inp, "linuxcnc", {"tables": tables, "extrapolation": extrapolation,
                                       "volume": volume, "kinematics": kinematics})
    tables_method = tables
    tables: dict[str, str] = {}
    trims: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    slopes: dict[str, float] = {}
    for axis in AXES:
        nominal = inp.positions(axis)
        sign = _chain_sign(inp, axis)
        component = components[axis]
        fwd_err = fit.table(axis, axis)
        if axis in reverse:
            rev = np.asarray(reverse[axis], dtype=float)
            rev_err = fwd_err + sign * rev - component  # the fitted table + the reversal
        else:
            rev_err = fwd_err
        slope = 0.0
        if scale == "matrix":
            slope = float(np.polyfit(nominal, fwd_err, 1)[0]) if nominal.size > 1 else 0.0
        slopes[axis] = slope
        half = 0.5 * (lash or {}).get(axis, 0.0)  # LinuxCNC's ±b/2 (compute_screw_comp)
        fwd = -(fwd_err - slope * nominal) + half
        rev = -(rev_err - slope * nominal) - half
        for name, values in (("forward", fwd), ("reverse", rev)):
            worst = int(np.argmax(np.abs(values)))
            if abs(values[worst]) > max_trim:
                raise ExportError(
                    f"axis {axis}: {name} trim {values[worst]:.6g} mm at {nominal[worst]:g} mm "
                    f"exceeds {max_trim:g} mm (units? a bad fit?)")
        tables[axis] = _table_text(axis, nominal, fwd, rev)
        trims[axis] = (nominal, fwd, rev)

    square = {}
    for name in ("EC0Y", "EB0Z", "EA0Z"):
        value = float(inp.squareness.get(name, 0.0))
        if not math.isfinite(value):
            raise ExportError(f"squareness {name} is not finite ({value})")
        square[name] = value
    matrix = _matrix(square, slopes if scale == "matrix" else {a: 0.0 for a in AXES})
    if kinematics in MATRIX_KINS:
        _check_matrix(inp, matrix, max_trim)
    hal = (_hal_text(inp, matrix, square, slopes, scale, kinematics)
           if kinematics in MATRIX_KINS else None)
    notes = [*squareness_notes(inp, square, kinematics), backlash_note(lash)]
    if kinematics in MATRIX_KINS:
        notes.append(_joint_room_note(inp, matrix))
    notes += [fit.summary(), *describe(inp, tables_method, extrapolation, volume)[1:]]
    at_home = {a: (float(np.interp(homes[a], n, f)), float(np.interp(homes[a], n, r)))
               for a, (n, f, r) in trims.items()}
    from reports.export.stated import reference_warnings

    warnings = home_trim_warning(inp, homes, at_home, home_trim_limit, tables_method)
    warnings += reference_warnings(inp, "linuxcnc")
    ini = _ini_text(inp, joint_of, kinematics, scale, notes + [str(w) for w in warnings],
                    lash)
    return {"tables": tables, "ini": ini, "hal": hal, "matrix": matrix, "trims": trims,
            "scale": slopes, "notes": notes, "fit": fit, "home": homes,
            "home_trims": at_home, "warnings": warnings, "backlash": lash}


#: Largest backlash accepted, mm (volmap's plausibility limit, as ``max_trim``).
MAX_BACKLASH_MM = 1.0
#: Where LinuxCNC ignores ``[JOINT_n] BACKLASH`` with a COMP_FILE (module docstring).
BACKLASH_SOURCE = "src/emc/motion/control.c, compute_screw_comp"


def backlash_of(backlash: float | Mapping[str, float] | None) -> dict[str, float] | None:
    """The backlash per axis, mm: one number for every axis or a mapping of X, Y and Z (all
    three: a joint left out would silently lose its backlash compensation); None: not stated.

    Raises
    ------
    ExportError
        An axis missing or unknown, a value that is not a finite number in 0 … 1 mm.
    """
    if backlash is None:
        return None
    given = dict(backlash) if isinstance(backlash, Mapping) else {a: backlash for a in AXES}
    unknown = sorted(set(given) - set(AXES))
    if unknown:
        raise ExportError(f"backlash: unknown axis {unknown[0]!r} (X, Y, Z)")
    missing = [a for a in AXES if a not in given]
    if missing:
        raise ExportError(f"backlash: {', '.join(missing)} not stated: give every axis "
                          "(backlash=X=...,Y=...,Z=..., mm; 0 for a joint without backlash), "
                          "or one number for all")
    out = {}
    for axis in AXES:
        value = given[axis]
        if (isinstance(value, bool) or not isinstance(value, int | float)
                or not math.isfinite(value) or not 0.0 <= value <= MAX_BACKLASH_MM):
            raise ExportError(f"backlash.{axis}: must be a number of mm in 0 … "
                              f"{MAX_BACKLASH_MM:g}, not {value!r}")
        out[axis] = float(value)
    return out


def backlash_note(lash: Mapping[str, float] | None) -> str:
    """One line for the INI snippet, the command and README.txt: that the tables replace
    ``[JOINT_n] BACKLASH`` and what they carry of it."""
    head = ("[JOINT_n] BACKLASH: LinuxCNC ignores it while a COMP_FILE is loaded ("
            f"{BACKLASH_SOURCE}); these tables replace it")
    if lash is None:
        return (head + ": backlash NOT STATED, the tables carry none (reverse = forward; the "
                "map records no approach direction): state it with --set backlash=X=...,Y=...,"
                "Z=... (mm) or backlash=0")
    if not any(lash.values()):
        return (head + ": backlash stated 0 for every joint, the tables carry none (reverse "
                "= forward; the map records no approach direction)")
    return (head + " and carry the backlash stated, forward = trim + b/2, reverse = trim - b/2 "
            "(LinuxCNC's own rule): " + ", ".join(f"{a} b = {lash[a]:g} mm" for a in AXES)
            + "; the map records no approach direction, so the reversal is that b alone")


def _home(inp: CompensationInput, home) -> dict[str, float]:
    """The home position per axis, mm: ``home`` (one number or per axis), else the map's
    reference position, else 0; a default is clipped into the travel, a given one refused
    outside it."""
    default = {a: min(max(float((inp.reference or {}).get(a, 0.0)), inp.travel[a][0]),
                      inp.travel[a][1]) for a in AXES}
    if home is None:
        return default
    given = dict(home) if isinstance(home, Mapping) else {a: home for a in AXES}
    out = dict(default)
    for axis, value in given.items():
        if axis not in AXES:
            raise ExportError(f"home: unknown axis {axis!r} (X, Y, Z)")
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(
                value):
            raise ExportError(f"home.{axis}: must be a finite number of mm, not {value!r}")
        lo, hi = inp.travel[axis]
        if not lo - 1e-9 <= value <= hi + 1e-9:
            raise ExportError(f"home.{axis}: {value:g} mm is outside the travel {lo:g} … "
                              f"{hi:g} mm")
        out[axis] = float(value)
    return out


def home_trim_warning(inp: CompensationInput, homes: Mapping[str, float],
                      at_home: Mapping[str, tuple[float, float]], limit: float,
                      tables: str) -> list:
    """One warning (reports/export/stated.ExportWarning) when a trim at the home position
    exceeds ``limit`` (mm), else none.

    LinuxCNC applies no trim to a joint that has not moved since start-up
    (``compute_screw_comp`` keeps the previous correction at zero velocity): a joint homed
    without a move sits at home uncompensated, and its first move steps it by the trim there
    (docs/export-linuxcnc.md, the comp filter's blind window)."""
    worst = {a: max(abs(f), abs(r)) for a, (f, r) in at_home.items()}
    if max(worst.values()) <= limit:
        return []
    where = ", ".join(f"{a} {homes[a]:g}" for a in AXES)
    trims = ", ".join(f"{a} {at_home[a][0] * 1e3:+.2f} µm" + (
        f" (reverse {at_home[a][1] * 1e3:+.2f} µm)" if at_home[a][1] != at_home[a][0] else "")
        for a in AXES)
    ref = inp.reference or {}
    if tables == "lsq":
        lines_hint = ("or export --tables lines --extrapolation model (the component values, "
                      "zero at the map's reference position "
                      + ", ".join(f"{a} {ref.get(a, 0.0):g}" for a in AXES) + " mm)")
    else:
        lines_hint = "or give the home position (--set home=X=...,Y=...,Z=...) if it differs"
    from reports.export.stated import ExportWarning

    short = (f"trim at home ({where} mm): " + ", ".join(
        f"{a} {at_home[a][0] * 1e3:+.2f}" for a in AXES) + f" µm, above {limit * 1e3:g} µm: "
        "move each joint once after homing"
        + (", or --tables lines --extrapolation model" if tables == "lsq" else ""))
    text = (f"warning: the tables' trim at the home position ({where} mm) is {trims}, above "
            f"{limit * 1e3:g} µm: LinuxCNC applies no trim until a joint first moves, so a "
            "joint homed without a move is uncompensated at home and its first move steps it "
            "by that much (a step inside the comp filter's blind window, 5..10 µm at 20000 "
            "mm/s^2 and 1 ms, is never applied: docs/export-linuxcnc.md); after homing, move "
            f"each joint once (away and back) before measuring or cutting, {lines_hint}")
    return [ExportWarning(text, short)]


def _joint_room_note(inp: CompensationInput, c: np.ndarray) -> str:
    """joint = C·p lies beyond the axis travel near its corners: how far, per joint (µm)."""
    corners = np.array(np.meshgrid(*[inp.travel[a] for a in AXES])).reshape(3, -1).T
    shift = np.abs(corners @ (c - np.eye(3)).T).max(axis=0)
    return ("joint = C*p reaches beyond the axis travel at its corners by up to "
            + ", ".join(f"{a} {s * 1e3:.1f} µm" for a, s in zip(AXES, shift, strict=True))
            + ": the [JOINT_n] MIN_LIMIT/MAX_LIMIT need that room beyond the [AXIS_] limits")


def squareness_left(inp: CompensationInput, square: Mapping[str, float]) -> dict[str, float]:
    """How much each squareness error changes its axis's error over the travel, mm.

    DESIGN.md: x error = −EC0Y·y + EB0Z·z, y error = −EA0Z·z; so EC0Y alone changes the x
    error by |EC0Y|·(Y travel) from one end of Y to the other, EB0Z the x error by
    |EB0Z|·(Z travel), EA0Z the y error by |EA0Z|·(Z travel). Independent of the datum.
    """
    span = {a: float(inp.travel[a][1] - inp.travel[a][0]) for a in AXES}
    return {"EC0Y": abs(square["EC0Y"]) * span["Y"], "EB0Z": abs(square["EB0Z"]) * span["Z"],
            "EA0Z": abs(square["EA0Z"]) * span["Z"]}


def squareness_notes(inp: CompensationInput, square: Mapping[str, float],
                     kinematics: str) -> list[str]:
    """One-line statements of what the export does with squareness (for the INI snippet and the
    command's summary)."""
    if kinematics in MATRIX_KINS:
        return [f"squareness compensated by {kinematics} ("
                + ", ".join(f"{k} = {v * 1e6:+.2f} µrad" for k, v in square.items()) + ")",
                MATRIX_KINS[kinematics]]
    left = squareness_left(inp, square)
    what = {"EC0Y": ("an x", "Y"), "EB0Z": ("an x", "Z"), "EA0Z": ("a y", "Z")}
    parts = [f"{k} = {square[k] * 1e6:+.2f} µrad leaves {what[k][0]} error that changes by "
             f"{left[k] * 1e3:.2f} µm over the {what[k][1]} travel" for k in what]
    x_range = (left["EC0Y"] + left["EB0Z"]) * 1e3
    return ["squareness is NOT compensated with trivkins (per-joint tables cannot hold an error "
            "of one axis that grows with another axis's position):",
            *[f"  {p}" for p in parts],
            f"  together up to {x_range:.2f} µm in x and {left['EA0Z'] * 1e3:.2f} µm in y "
            "across the working volume (corner to corner);",
            "  to compensate it: --kinematics volmapkins (LinuxCNC 2.9 and later, a module built "
            "with halcompile) or matrixkins (2.10 and later)."]


# ---------------------------------------------------------------- pieces


def _joint_map(joints: Mapping[str, int] | None, kinematics: str) -> dict[str, int]:
    mapping = dict(DEFAULT_JOINTS if joints is None else joints)
    if sorted(mapping) != sorted(AXES):
        raise ExportError(f"joints: needs exactly the axes X, Y, Z, got {sorted(mapping)}")
    for axis, n in mapping.items():
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or not (
                0 <= n < EMCMOT_MAX_JOINTS):
            raise ExportError(f"joints.{axis}: joint number must be an integer 0 … "
                              f"{EMCMOT_MAX_JOINTS - 1}, not {n!r}")
    if len(set(mapping.values())) != len(mapping):
        raise ExportError(f"joints: two axes on one joint: {mapping}")
    if kinematics in MATRIX_KINS and mapping != DEFAULT_JOINTS:
        raise ExportError(f"{kinematics} maps joints 0, 1, 2 to X, Y, Z; another joint mapping "
                          "needs kinematics='trivkins' (squareness then not compensated)")
    return {a: int(n) for a, n in mapping.items()}


def _chain_sign(inp: CompensationInput, axis: str) -> float:
    """+1 for an axis carrying the tool, −1 for one carrying the workpiece (DESIGN.md error
    model: Δp = Σ_tool δ − Σ_work δ + …), so that sign·EKK is the error of the commanded
    (tool relative to workpiece) coordinate."""
    if axis in inp.work_chain:
        return -1.0
    if axis in inp.tool_chain:
        return 1.0
    raise ExportError(f"axis {axis} is in neither the tool chain {inp.tool_chain} nor the work "
                      f"chain {inp.work_chain}")


def _sampled(inp: CompensationInput, name: str, at: np.ndarray) -> np.ndarray:
    """Component ``name`` at positions ``at`` (linear interpolation of its samples, exact when
    they were sampled there); refuses positions outside the sampled range and non-finite values."""
    q, v = inp.component(name)
    _check_finite(v, name, q)
    if q.size == 1:
        if not np.allclose(at, q[0]):
            raise ExportError(f"{name}: one sample at {q[0]:g} mm cannot cover {at[0]:g} … "
                              f"{at[-1]:g} mm")
        return np.full_like(at, v[0])
    tol = 1e-9 * max(1.0, float(np.max(np.abs(q))))
    if at[0] < q[0] - tol or at[-1] > q[-1] + tol:
        raise ExportError(f"{name}: sampled over {q[0]:g} … {q[-1]:g} mm, the table needs "
                          f"{at[0]:g} … {at[-1]:g} mm")
    return np.interp(at, q, v)


def _check_finite(values: np.ndarray, what: str, at: np.ndarray) -> None:
    bad = ~np.isfinite(values)
    if bad.any():
        i = int(np.argmax(bad))
        raise ExportError(f"{what}: value {values[i]} at {at[i]:g} mm is not finite")


def _fmt_nominal(v: float) -> str:
    return f"{v:.6f}"


def _fmt_trim(v: float) -> str:
    text = f"{v:.9f}"
    return "0.000000000" if text == "-0.000000000" else text


def _table_text(axis: str, nominal: np.ndarray, fwd: np.ndarray, rev: np.ndarray) -> str:
    lines = []
    previous = -math.inf
    for n, f, r in zip(nominal, fwd, rev, strict=True):
        text = _fmt_nominal(float(n))
        if not float(text) > previous:  # what the motion module would refuse
            raise ExportError(f"axis {axis}: nominal {text} does not increase (pitch too fine for "
                              "6 decimals)")
        previous = float(text)
        lines.append(f"{text} {_fmt_trim(float(f))} {_fmt_trim(float(r))}\n")
    return "".join(lines)


def _matrix(square: Mapping[str, float], slopes: Mapping[str, float]) -> np.ndarray:
    """C = (I + S + D)⁻¹: the machine moves to (I + S + D)·joint for the linear part of its
    error (S squareness, D scale), so commanding joint = C·p puts it at p."""
    m = np.eye(3)
    m[0, 1] += -square["EC0Y"]
    m[0, 2] += square["EB0Z"]
    m[1, 2] += -square["EA0Z"]
    for i, axis in enumerate(AXES):
        m[i, i] += slopes[axis]
    return np.linalg.inv(m)


def _check_matrix(inp: CompensationInput, c: np.ndarray, max_trim: float) -> None:
    if not np.all(np.isfinite(c)):
        raise ExportError("matrixkins matrix is not finite")
    corners = np.array(np.meshgrid(*[inp.travel[a] for a in AXES])).reshape(3, -1).T
    shift = np.abs(corners @ (c - np.eye(3)).T).max()
    if shift > max_trim:
        raise ExportError(f"matrixkins matrix moves a corner of the travel by {shift:.6g} mm, "
                          f"beyond {max_trim:g} mm (units? a bad fit?)")


def _stamp(inp: CompensationInput) -> str:
    when = datetime.now(UTC).strftime("%Y-%m-%d %H:%M:%S UTC")
    note = f"; {override_note(inp)}" if override_note(inp) else ""
    note += "".join(f"; {n}" for n in state_notes(inp))
    return f"{comment_text(inp.machine_name) or 'machine'}, written by volmap {when}{note}"


def _ini_text(inp: CompensationInput, joint_of: Mapping[str, int], kinematics: str, scale: str,
              notes: Sequence[str], lash: Mapping[str, float] | None = None) -> str:
    t = inp.tool_offset
    lines = [
        f"# volmap: LinuxCNC compensation for {_stamp(inp)}",
        "# Merge into the machine's INI file. Machine units must be mm ([TRAJ]LINEAR_UNITS = mm).",
        "# COMP_FILE_TYPE = 1: each line of a COMP_FILE is 'nominal forward_trim reverse_trim';",
        "# the trim is the CORRECTION (-error) added to the joint's commanded position.",
        f"# Tool (reflector) offset of the map: {t[0]:g}, {t[1]:g}, {t[2]:g} mm.",
        "# COMP_FILE paths are opened relative to the directory LinuxCNC runs in (the INI's own",
        "# directory when started by the linuxcnc script): keep the files next to the INI file.",
        "",
    ]
    if kinematics in MATRIX_KINS:
        lines += [
            *[f"# {n}".replace("µ", "u") for n in notes],
            "[KINS]",
            f"# {kinematics} (3-axis XYZ only) carries squareness"
            + (" and scale" if scale == "matrix" else "") + "; keep your JOINTS = line.",
            f"KINEMATICS = {kinematics}",
            "",
            "[HAL]",
            "# after the main HAL file (the one that loads [KINS]KINEMATICS)",
            f"HALFILE = {hal_file_name(kinematics)}",
            "",
        ]
    else:
        lines += ["# Kinematics: keep your [KINS] section (trivkins, LinuxCNC 2.9 and later). The",
                  "# tables hold the whole positioning correction, the scale included.",
                  *[f"# {n}".replace("µ", "u") for n in notes], ""]  # the INI stays ASCII
    for axis in AXES:
        carried = ("backlash not stated: none carried" if lash is None else
                   f"this table carries backlash {lash[axis]:g} mm (+-b/2)")
        lines += [f"[JOINT_{joint_of[axis]}]",
                  f"# axis {axis}; keep your BACKLASH = line: ignored with this COMP_FILE, "
                  f"{carried}",
                  f"COMP_FILE = {comp_file_name(axis)}",
                  "COMP_FILE_TYPE = 1",
                  ""]
    return "\n".join(lines)


def _hal_text(inp: CompensationInput, c: np.ndarray, square: Mapping[str, float],
              slopes: Mapping[str, float], scale: str, kinematics: str = "matrixkins") -> str:
    lines = [
        f"# volmap: {kinematics} calibration matrix for {_stamp(inp)}",
        f"# {kinematics}: X_joint = C_xx*X + C_xy*Y + C_xz*Z, likewise Y_joint and Z_joint.",
        "# C = inverse(I + S + D): the linear part of the machine's error moves it to",
        "# (I + S + D)*joint, so joint = C*commanded lands on the commanded position.",
        f"# S squareness (DESIGN.md): EC0Y = {square['EC0Y']:.6g}, EB0Z = {square['EB0Z']:.6g}, "
        f"EA0Z = {square['EA0Z']:.6g} rad",
        "#   (x error = -EC0Y*y + EB0Z*z, y error = -EA0Z*z).",
    ]
    if scale == "matrix":
        lines.append("# D scale (least-squares slope of the positioning error, in the matrix, not "
                     "in the COMP_FILEs): "
                     + ", ".join(f"{a} {slopes[a]:.6g}" for a in AXES))
    else:
        lines.append("# Scale: in the COMP_FILE tables (diagonal stays 1).")
    lines.append(f"# Replaces (does not add to) an earlier matrix; load after {kinematics} is "
                 "loaded.")
    for i, row in enumerate(MATRIX_NAMES):
        for j, name in enumerate(row):
            value = float(c[i, j])
            text = f"{value:.12f}"
            if text.lstrip("-") == "0.000000000000":
                text = "0.000000000000"
            lines.append(f"setp {kinematics}.{name} {text}")
    return "\n".join(lines) + "\n"
