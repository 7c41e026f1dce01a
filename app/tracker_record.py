"""The tracker scale u a map's U holds, from the session's record or its plan (review 3,
finding 10).

The run writes the plan's ``[tracker] scale_u_ppm`` into its start record (app/cli/run.py
``traceability_fields``), so the session's metadata holds it as ``tracker_scale_u_ppm``; an
export / import round trip carries it as a ``# tracker_scale_u_ppm:`` line (DESIGN.md: any
later stage can be re-run from the session file alone). :func:`scale_u` takes the session's
record first and the plan the session holds as the fallback (as for the machine temperature,
app/machine_state.py ``session_temperature``). When both are there and differ the larger is
used (a U that covers either statement) and the map warns.

Pure: metadata and plan text in, numbers and words out (no I/O).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass

SCALE_KEY = "tracker_scale_u_ppm"
"""The session metadata key of the tracker's stated scale u, ppm (the run's start record, an
imported table's ``# tracker_scale_u_ppm:`` line)."""

RECORDED = "the session's record: the run's start record or an imported table's '# {}:' line"
PLAN = "the plan's [tracker] {}"


def plan_tracker(plan_text: str) -> dict:
    """The plan's ``[tracker]`` table as TOML gives it ({} without; the plan was validated
    when it was loaded for the run)."""
    try:
        table = tomllib.loads(plan_text or "").get("tracker", {})
    except tomllib.TOMLDecodeError:
        return {}
    return table if isinstance(table, dict) else {}


@dataclass(frozen=True)
class ScaleU:
    """The tracker scale u the map uses.

    Attributes
    ----------
    u_ppm : float or None
        Standard uncertainty (1σ) of the tracker's length scale, ppm; None: stated nowhere.
    source : str
        Where it came from, in words (summary.json ``scale_type_b.source``).
    warning : str
        The map's warning when the session and the plan state different values ("" if not).
    """

    u_ppm: float | None
    source: str = ""
    warning: str = ""


def _number(value) -> float | None:
    if isinstance(value, bool):
        return None
    try:
        v = float(str(value).strip())
    except ValueError:
        return None
    return v if math.isfinite(v) else None


def scale_u(metadata: Mapping[str, object], plan_text: str, where: str = "") -> ScaleU:
    """The tracker scale u of a session: its metadata's :data:`SCALE_KEY`, else the plan's
    ``[tracker] scale_u_ppm``; both given and different: the larger, with a warning.

    Raises
    ------
    ValueError
        The session's value is not a number in 0 … ``procedures.plan.MAX_SCALE_U_PPM`` (the
        message names it; the caller adds the file).
    """
    from procedures.plan import MAX_SCALE_U_PPM

    raw = metadata.get(SCALE_KEY)
    recorded = None
    if raw is not None and str(raw).strip() != "":
        recorded = _number(raw)
        if recorded is None or not 0.0 <= recorded <= MAX_SCALE_U_PPM:
            raise ValueError(f"the session's {SCALE_KEY} {str(raw)!r} is not a number in "
                             f"0 … {MAX_SCALE_U_PPM:g} ppm")
    planned = _number(plan_tracker(plan_text).get("scale_u_ppm", ""))
    if recorded is None and planned is None:
        return ScaleU(None)
    if recorded is None:
        return ScaleU(planned, PLAN.format("scale_u_ppm"))
    said = RECORDED.format(SCALE_KEY)
    if planned is None or math.isclose(recorded, planned, rel_tol=1e-9, abs_tol=1e-12):
        return ScaleU(recorded, said + ("" if planned is None else
                                        ", the same as the plan's [tracker] scale_u_ppm"))
    larger = max(recorded, planned)
    return ScaleU(larger, f"the larger of {said} ({recorded:g} ppm) and the plan's [tracker] "
                  f"scale_u_ppm ({planned:g} ppm)",
                  f"tracker scale u: the session records {recorded:g} ppm, its plan's "
                  f"[tracker] scale_u_ppm states {planned:g} ppm: the larger, {larger:g} ppm, "
                  "is in U (give the certificate's value in both)")


__all__ = ["SCALE_KEY", "ScaleU", "plan_tracker", "scale_u"]
