"""The sign each controller's tables rest on, what they would leave with the other sign, and
the one-node test that settles it (review 2, finding 8).

The sign of a table value is stated by the controller's documentation for LinuxCNC (its
source: the trim is added to the commanded position, and the real LinuxCNC 2.9 applies it so,
tests/test_linuxcnc.py) and for SINUMERIK's MSEC tables (K3: a positive value moves the axis in
the negative direction). It is **assumed** for SINUMERIK's CEC tables, for HEIDENHAIN's
``*.COM`` tables and for FANUC's pitch error data (docs/export-sinumerik.md, -heidenhain.md,
-fanuc.md, "Sign"), and for ISG's error list (docs/export-grid-isg.md). With the opposite sign
a table adds its error instead of removing it: what the tables would then leave is computed
here from the same tables and on the same grid as the stated residual
(:func:`reports.export.tables.residual`):

    left(s) = |e(p) − Σ_k s_k T_k(p)|,  s_k = +1 (assumed sign), −1 for the tables the
    opposite sign flips (SINUMERIK: the CEC tables; HEIDENHAIN, FANUC: all)          (1)

and the one-node test (move to one compensation node, compare the axis with the compensation
off and on) names the node where the tables move the axis most and by how much, so a wrong
sign shows as a move of the opposite direction. Pure: no I/O.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from reports.export.base import AXES, CompensationInput


@dataclass(frozen=True)
class SignBasis:
    """What a format's sign rests on.

    Attributes
    ----------
    doc : str
        The page whose "Sign" section states it.
    assumed : str
        What is assumed (not stated by the sources found); "" when the sign is sourced.
    flips : str
        Which tables the opposite sign turns round in (1): ``"cross"`` (SINUMERIK's CEC) or
        ``"all"``.
    holds : str
        What a written value is: ``"error"`` (the control moves the axis by −value) or
        ``"correction"`` (by +value).
    source : str
        Why volmap writes this sign.
    """

    doc: str
    assumed: str
    flips: str
    holds: str
    source: str


#: Per format: the page, what is assumed, what the opposite sign flips, what a value is, why.
SIGNS: dict[str, SignBasis] = {fmt: SignBasis(*row) for fmt, *row in (
    ("linuxcnc", "docs/export-linuxcnc.md", "", "all", "correction",
     "the trim is added to the joint's commanded position (src/emc/motion/control.c, "
     "output_to_hal; checked in the real LinuxCNC 2.9, tests/test_linuxcnc.py)"),
    ("sinumerik", "docs/export-sinumerik.md", "the CEC ($AN_CEC) sign", "cross", "error",
     "MSEC: a positive value moves the axis in the negative direction (SINUMERIK K3); CEC: "
     "assumed to be the same, the sources found do not say"),
    ("heidenhain", "docs/export-heidenhain.md", "the sign of the *.COM values", "all", "error",
     "stated for the TNC 4xx (positive if the travel is too long), assumed for the MANUALplus "
     "620 / TNC 640"),
    ("fanuc", "docs/export-fanuc.md", "the sign of the pitch error data", "all", "correction",
     "the data are the compensation amount the control adds; no public source found says "
     "that a positive value moves the axis in the positive direction"),
    ("isg", "docs/export-grid-isg.md", "the sign of the error list (negate unset)", "all",
     "error", "written as errors with negate unset; the pages found do not settle it"),
    ("grid", "docs/export-grid-isg.md", "", "all", "correction",
     "volmap's own format: correction = -(actual - nominal), command nominal + correction "
     "(the file's own sign line)"))}


def table_described(inp: CompensationInput, fit, fmt: str, squareness: str = "merge",
                    flip: bool = False, assumed_only: bool = False
                    ) -> Callable[[np.ndarray], np.ndarray]:
    """The error the SINUMERIK / HEIDENHAIN tables of ``fit`` (a
    :class:`reports.export.tables.TableFit`) remove at commanded positions (n, 3), mm, as the
    control applies them with the assumed sign, or (``flip``) the opposite one (1);
    ``assumed_only``: only the tables whose sign is assumed (SINUMERIK: the CEC tables, what
    its one-node test switches).

    SINUMERIK ``squareness="separate"``: the squareness is in CEC tables of its own (the fit
    leaves it out); ``"none"``: in no table."""
    from reports.export.tables import _squareness_field, table_sum

    basis = SIGNS[fmt]
    own = {k: v for k, v in fit.tables.items() if k[0] == k[1]}
    if assumed_only and basis.flips == "cross":
        own = {}
    cross = {k: v for k, v in fit.tables.items() if k[0] != k[1]}
    s_cross = -1.0 if flip else 1.0
    s_own = -1.0 if flip and basis.flips == "all" else 1.0

    def described(p: np.ndarray) -> np.ndarray:
        out = (s_own * table_sum(own, fit.positions, p)
               + s_cross * table_sum(cross, fit.positions, p))
        if fmt == "sinumerik" and squareness == "separate":
            out = out + s_cross * _squareness_field(inp, p)
        return out

    return described


def opposite_residual(inp: CompensationInput, fit, described_flipped) -> tuple[float, float]:
    """(RMS, max) of what the tables would leave with the opposite sign, mm, on the grid and
    at the tool offset of the stated residual (1)."""
    from reports.export.tables import residual

    return residual(inp, fit.volume, fit.tool_offset, described_flipped)


def sign_warning(fmt: str, after: tuple[float, float], opposite: tuple[float, float]):
    """The line the export prints, the report's row carries and README.txt holds for a format
    whose sign is assumed (an ExportWarning of reports/export/stated.py): ``after`` (RMS, max)
    mm what the tables leave with the assumed sign, ``opposite`` with the other one (1)."""
    from reports.export.stated import ExportWarning

    b = SIGNS[fmt]
    rms, peak = (v * 1e3 for v in opposite)
    which = "the CEC tables' " if b.flips == "cross" else "the "
    text = (f"warning: sign assumed ({b.doc}): confirm with the one-node test before use "
            f"(README.txt of the export): {b.assumed} is not stated by the sources found; "
            f"with {which}opposite sign these tables would leave RMS {rms:.2f} µm, max "
            f"{peak:.2f} µm (instead of RMS {after[0] * 1e3:.2f} µm, max "
            f"{after[1] * 1e3:.2f} µm)")
    short = (f"sign assumed ({b.doc}): confirm with the one-node test (with {which}opposite "
             f"sign they would leave RMS {rms:.2f}, max {peak:.2f} µm)")
    return ExportWarning(text, short)


def node_check(inp: CompensationInput, fmt: str, described: Callable[[np.ndarray], np.ndarray],
               tables: Mapping[tuple[str, str], np.ndarray] | None = None,
               positions: Mapping[str, np.ndarray] | None = None) -> list[str]:
    """The one-node test for README.txt: the compensation node where the tables move one axis
    most, and by how much (``described`` with the assumed sign: the error they remove).

    The node: of every table ``(input, output)`` the node of the input axis inside its travel
    with the largest |value|, the other axes at the map's reference position (clipped into the
    travel); the
    move expected there is −described(p) of the output axis (the tables remove the error they
    describe: the machine moves by the correction).
    """
    b = SIGNS[fmt]
    ref = {a: min(max(float((inp.reference or {}).get(a, 0.0)), inp.travel[a][0]),
                  inp.travel[a][1]) for a in AXES}
    best = None
    for (i, o), v in (tables or {}).items():
        if b.flips == "cross" and i == o:
            continue  # SINUMERIK: only the CEC sign is assumed
        q = np.asarray(positions[i], dtype=float)
        lo, hi = inp.travel[i]
        inside = (q >= lo - 1e-9) & (q <= hi + 1e-9)  # a node the machine can move to
        if not inside.any():
            continue
        j = int(np.argmax(np.where(inside, np.abs(v), -1.0)))
        p = np.array([[float(q[j]) if a == i else ref[a] for a in AXES]])
        move = -float(described(p)[0, AXES.index(o)])
        if best is None or abs(move) > abs(best[2]):
            best = (i, o, move, p[0])
    if best is None:
        return []
    i, o, move, p = best
    where = ", ".join(f"{a} {p[k]:g}" for k, a in enumerate(AXES))
    off = {"sinumerik": "the CEC tables off (MD32710 $MA_CEC_ENABLE = 0 or SD41300 "
                        "$SN_CEC_TABLE_ENABLE[t] = 0) and on",
           "heidenhain": "the compensation off (the *.CMA line not active) and on",
           "fanuc": "the pitch error compensation off and on (or the laser reading with and "
                    "without the data)",
           "linuxcnc": "the COMP_FILE lines removed (the joint's BACKLASH then applies "
                       "again) and in place (restart between), after a move in +"}.get(
               fmt, "the compensation off and on")
    lines = [f"One-node test ({'settles the assumed sign' if b.assumed else 'confirms the sign'}"
             f"; {b.doc}, \"Sign\"): move to {where} mm (the node of axis {i} where the "
             f"tables move {o} most) and measure the {o} position with a dial indicator or "
             f"the laser with {off}.",
             f"  Expected: with the compensation on, {o} stands {move * 1e3:+.2f} um from where "
             "it stands with it off (the position display unchanged).",
             f"  If it stands {-move * 1e3:+.2f} um off instead, the sign is the opposite one: "
             + {"sinumerik": "export again with the other --set cec_holds= (error / "
                             "correction).",
                "heidenhain": "the tables must be negated; do not use them.",
                "fanuc": "the data must be negated; do not use them.",
                "linuxcnc": "LinuxCNC is not applying these files as its source does; do not "
                            "use them."}.get(fmt, "do not use the tables.")]
    return lines


def volumetric_check(inp: CompensationInput, fmt: str) -> list[str]:
    """The one-node test of a volumetric table (``grid``, ``isg``): of the map's pitch nodes in
    the measured range, the one where the modelled error at the export's tool offset is
    largest, and the move the compensation must make there (−e, the correction)."""
    rng = inp.measured_range or {a: inp.travel[a] for a in AXES}
    axes = []
    for a in AXES:
        q = inp.positions(a)
        inside = q[(q >= rng[a][0] - 1e-9) & (q <= rng[a][1] + 1e-9)]
        axes.append(inside if inside.size else q)
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    e = np.asarray(inp.volumetric(grid, np.asarray(inp.tool_offset, dtype=float)), float)
    k = int(np.argmax(np.abs(e).max(axis=1)))
    o = int(np.argmax(np.abs(e[k])))
    where = ", ".join(f"{a} {grid[k, i]:g}" for i, a in enumerate(AXES))
    move = -float(e[k, o])
    b = SIGNS[fmt]
    return [f"One-node test ({'settles the assumed sign' if b.assumed else 'confirms the sign'}"
            f"; {b.doc}): move to {where} mm (a node of the map's pitch, inside the measured "
            f"range, where the map's error is largest) and measure the {AXES[o]} position with "
            "the laser with the volumetric compensation off and on.",
            f"  Expected: with it on, {AXES[o]} stands {move * 1e3:+.2f} um from where it "
            "stands with it off (the correction of the map's error there).",
            f"  If it stands {-move * 1e3:+.2f} um off instead, the sign is the opposite one: "
            "do not use the tables."]


__all__ = ["SIGNS", "SignBasis", "node_check", "opposite_residual", "sign_warning",
           "table_described", "volumetric_check"]
