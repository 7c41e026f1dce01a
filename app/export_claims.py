"""What ``volmap export`` may write: only what the error map determines, and how well.

An error map states which components and squareness terms its data determine (``determined``
and ``not_determined`` in model.json and summary.json; app/errormap/assess.py: a component is
not determined when its u exceeds what the measurement can bound, or a fixed parameter merges
into it). A compensation table made from a not-determined term loads noise — or the
unobservable rigid part of the map — into the controller (review finding 2, session 4: on the
seed-000 grid the loaded grid made the simulated machine 39 µm wrong where it was 13 µm).

The export therefore refuses (one line, exit status 2, nothing written) when a term it writes
is not determined, unless ``--allow-undetermined``; then every header that has room for a
comment states it (:data:`OVERRIDE_NOTE`). Which terms a format writes (:func:`written`):

- ``grid``, ``isg``: the whole 3-D correction, every component and squareness;
- the 1-D tables (``linuxcnc``, ``sinumerik``, ``heidenhain``, ``fanuc``) with ``--tables lsq``
  (the default): every component, since the tables are fitted to the volumetric error, in which
  each component enters through its lever arms; with ``--tables lines``: the positioning and
  straightness components on the reference lines (EXX … EZZ);
- squareness where the format carries it: ``grid``/``isg``, LinuxCNC ``volmapkins`` /
  ``matrixkins`` (its matrix), SINUMERIK ``squareness`` ``merge`` / ``separate`` and HEIDENHAIN
  ``merge`` (the cross tables); not LinuxCNC ``trivkins``, FANUC, or ``squareness=none``.

The tables' "left by the tables" figure says how well they reproduce the *model*; what the
machine is left with after loading them is unknown by at least the map's own u, so the export
prints the map's U beside it (:func:`map_u_line`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from app.errormap.model import COMPONENTS, SQUARENESS
from app.errors import InputError

LINEAR = tuple(c for c in COMPONENTS if c[1] in "XYZ")
"""Positioning and straightness (EXX, EYX, EZX, …): what the reference-line tables hold."""

OVERRIDE_FLAG = "--allow-undetermined"

OVERRIDE_NOTE = ("EXPORTED WITH --allow-undetermined: NOT DETERMINED BY THE ERROR MAP, WRITTEN "
                 "ANYWAY: {names}")
"""The header statement of an export made with the override (ASCII: every format takes it)."""


def written(fmt: str, options: Mapping[str, object]) -> list[str]:
    """The components and squareness terms ``volmap export --format fmt`` writes (module
    docstring), in ISO 230-1 order."""
    if fmt in ("grid", "isg"):
        return [*COMPONENTS, *SQUARENESS]
    names = list(LINEAR if options.get("tables", "lsq") == "lines" else COMPONENTS)
    square = {"linuxcnc": options.get("kinematics", "trivkins") in ("volmapkins", "matrixkins"),
              "sinumerik": options.get("squareness", "merge") in ("merge", "separate"),
              "heidenhain": options.get("squareness", "merge") == "merge",
              "fanuc": False}[fmt]
    return names + (list(SQUARENESS) if square else [])


def undetermined(data: Mapping, fmt: str, options: Mapping[str, object]) -> dict[str, str]:
    """The written terms the map's model.json ``data`` declares not determined, with the
    map's reason (its ``not_determined``, and any ``determined`` entry that is false)."""
    reasons = dict(data.get("not_determined") or {})
    for name, ok in (data.get("determined") or {}).items():
        if ok is False:
            reasons.setdefault(name, "not determined by the map")
    return {n: str(reasons[n]) for n in written(fmt, options) if n in reasons}


def check_determined(data: Mapping, fmt: str, options: Mapping[str, object], source: str,
                     allow: bool) -> str:
    """Refuse an export that writes a not-determined term, or return the header note.

    Returns
    -------
    str
        "" when every written term is determined; with ``allow``, the :data:`OVERRIDE_NOTE`
        naming the terms.

    Raises
    ------
    InputError
        A written term is not determined and ``allow`` is false (one line, exit status 2).
    """
    bad = undetermined(data, fmt, options)
    if not bad:
        return ""
    names = ", ".join(bad)
    if allow:
        return OVERRIDE_NOTE.format(names=names)
    first = next(iter(bad))
    raise InputError(f"--format {fmt} would write {names}, which the error map does not "
                     f"determine ({first}: {bad[first]}); nothing written. Measure what "
                     f"determines them, or export anyway with {OVERRIDE_FLAG} (the files' "
                     "headers then say so)", source)


def largest_map_u(model, pitch, region, tool_offset, u_lof_max_um: float | None
                  ) -> tuple[float, list[float]]:
    """The largest 1σ of the modelled error vector over ``region`` at ``tool_offset``
    (:func:`app.errormap.volumetric.largest_u`), with a rejected fit's lack of fit
    (``u_lof_max_um``, µm; None or 0: none) in quadrature, mm, and where (mm): README.txt's
    "U = 2u up to" and summary.json's ``grid_u_largest_measured_region`` (review 3, #18)."""
    from app.errormap.volumetric import largest_u

    u, at = largest_u(model, pitch, region, tool_offset)
    return math.hypot(u, (u_lof_max_um or 0.0) * 1e-3), at


def map_u_line(model, data: Mapping, tool_offset=(0.0, 0.0, 0.0)) -> str:
    """The map's own expanded uncertainty where it was measured, for beside "left by the
    tables": the largest U = 2u of the modelled error vector at the tool offset over the
    measured region (:func:`app.errormap.volumetric.largest_u`), and the volumetric max there
    with its U (:func:`app.errormap.volumetric.volumetric_with_u`: the verdict's, summary.json's,
    compare's and history's figure at tool offset 0), µm. A rejected model fit adds its lack of
    fit (max residual / √3) to both (review 2, finding 11)."""
    from app.errormap.volumetric import volumetric_with_u

    rng = data.get("measured_range_mm") or None
    region = {a: (float(v[0]), float(v[1])) for a, v in rng.items()} if rng else None
    pitch = (data.get("kinematics") or {}).get("pitch") or None
    vol = volumetric_with_u(model, pitch, region, tool_offset)
    u, at = largest_map_u(model, pitch, region, tool_offset, vol["u_lof_max_um"])
    u_um = u * 1e3
    lof = {"included": " (with the model's lack of fit: its fit was rejected)",
           "unknown": " (without the model's lack of fit: its fit was rejected and the "
           "model.json does not record the residuals)"}.get(vol["lack_of_fit"], "")
    where = "the measured region" if region else "the travel (the map states no measured range)"
    return (f"the map itself: U = 2u up to {2 * u_um:.3g} um (k = 2) of the modelled error "
            f"in {where} (at {', '.join(f'{v:g}' for v in at)} mm){lof}: 'left by the tables' "
            "is what the tables leave of the model, not of the machine, which is left with the "
            f"model's own error (±U) besides; its volumetric max there {vol['max_um']:.2f} ± "
            f"{2 * vol['u_max_um']:.2f} um (U)")


__all__ = ["OVERRIDE_FLAG", "check_determined", "largest_map_u", "map_u_line", "undetermined",
           "written"]
