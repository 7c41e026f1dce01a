"""What every compensation writer receives, and the error it raises.

Conventions (DESIGN.md): error = actual - nominal (ISO 230-2), correction = -error. Component
values here are ERRORS: translations in mm, rotations in rad, each a function of its own axis
position, zero at the machine's reference position. Every writer states which sign its
controller wants and converts.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from app.textcheck import plain_line

AXES = ("X", "Y", "Z")
TRANSLATIONS = {a: (f"EX{a}", f"EY{a}", f"EZ{a}") for a in AXES}
ROTATIONS = {a: (f"EA{a}", f"EB{a}", f"EC{a}") for a in AXES}
POSITIONING = {a: f"E{a}{a}" for a in AXES}  # EXX, EYY, EZZ
SQUARENESS = ("EC0Y", "EB0Z", "EA0Z")


class ExportError(ValueError):
    """The controller could not load what was asked (too many points, values out of range)."""


@dataclass(frozen=True)
class CompensationInput:
    """An error map ready to be written as compensation tables.

    Attributes
    ----------
    machine_name : str
    travel : dict of str to (float, float)
        "X", "Y", "Z" -> (min, max), mm.
    pitch : dict of str to float
        Compensation pitch per axis, mm.
    tool_chain, work_chain : tuple of str
        Kinematic chain from the base (DESIGN.md "Error model").
    components : pandas.DataFrame
        Columns axis, position (mm), component (ISO 230-1 name, e.g. "EXX", "EYX", "ECX"),
        value (error: mm or rad), u (1-sigma, same unit), sampled at ``pitch`` over the travel.
    squareness : dict of str to float
        EC0Y, EB0Z, EA0Z, rad (EC0Y > 0: angle between +X and +Y larger than 90 degrees).
    volumetric : callable
        ``volumetric(commanded (n, 3) mm, t (3,) mm) -> (n, 3)`` the modelled error vector
        (actual - nominal) of the reflector at commanded positions with tool offset t.
    tool_offset : (3,) float
        The reflector/tool offset the volumetric tables are made for, mm.
    measured_range : dict of str to (float, float), optional
        "X", "Y", "Z" -> (min, max) commanded positions the map was measured over, mm (None:
        not known; the tables then treat the whole travel as measured).
    reference : dict of str to float, optional
        The map's reference position (where its components are zero), mm (None: not known).
    baseline : dict of (input, output) to (n,) float, optional
        ``volmap export --baseline`` (app/export_baseline.py): the tables active when the map
        (a re-check) was measured, as errors at the input axis's nodes (:meth:`positions`),
        mm; ``volumetric`` is then the error without them (eq. 1 there) and the 1-D tables
        fitted are these plus the increments (reports/export/tables.py, eq. 4).
    """

    machine_name: str
    travel: dict[str, tuple[float, float]]
    pitch: dict[str, float]
    tool_chain: tuple[str, ...]
    work_chain: tuple[str, ...]
    components: pd.DataFrame
    squareness: dict[str, float]
    volumetric: Callable[[np.ndarray, np.ndarray], np.ndarray]
    tool_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    notes: dict[str, str] = field(default_factory=dict)
    measured_range: dict[str, tuple[float, float]] | None = None
    reference: dict[str, float] | None = None
    baseline: dict[tuple[str, str], np.ndarray] | None = None

    def __post_init__(self) -> None:
        """Defence in depth (the loaders refuse it first): no user text that would start a
        new line, statement or section in a controller file."""
        for what, text in (("machine name", self.machine_name),
                           *((f"note {k!r}", v) for k, v in self.notes.items())):
            try:
                plain_line(str(text), what)
            except ValueError as exc:
                raise ExportError(str(exc)) from None

    def component(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(positions mm, error values) of one component, in increasing position."""
        rows = self.components[self.components["component"] == name].sort_values("position")
        if rows.empty:
            raise ExportError(f"the error map has no component {name}")
        return rows["position"].to_numpy(float), rows["value"].to_numpy(float)

    def positions(self, axis: str) -> np.ndarray:
        """The compensation positions of ``axis`` (travel at ``pitch``), mm."""
        lo, hi = self.travel[axis]
        n = round((hi - lo) / self.pitch[axis])
        return np.linspace(lo, hi, n + 1)


def override_note(inp: CompensationInput) -> str:
    """The header statement of an export made with ``--allow-undetermined`` (app/export_claims
    .py), or "": every writer puts it in its header comment."""
    return str(inp.notes.get("override", ""))


#: The machine-state notes every writer states in each header that has room, after the
#: override note: the ``--increment`` statement of a re-check's tables and the map's thermal
#: basis (app/machine_state.py; review 2, findings 3 and 20).
STATE_NOTES = ("compensation", "thermal")


def state_notes(inp: CompensationInput) -> list[str]:
    """The statements of :data:`STATE_NOTES` this export carries (ASCII, one line each)."""
    return [str(inp.notes[k]) for k in STATE_NOTES if inp.notes.get(k)]


def comment_text(text: str, *, ascii_only: bool = False) -> str:
    """User text for a one-line comment of a controller file: refused if it holds a line
    break or control character (ExportError); with ``ascii_only`` other characters outside
    printable ASCII become '?' (files the controller reads as ASCII)."""
    try:
        text = plain_line(str(text), "text")
    except ValueError as exc:
        raise ExportError(str(exc)) from None
    return "".join(c if 32 <= ord(c) < 127 else "?" for c in text) if ascii_only else text
