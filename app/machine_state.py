"""The state of the machine an error map describes: the controller's compensation and the
thermal basis (review 2, findings 3, 4, 19, 20).

An error map is of the machine *as measured*. Two facts of that machine decide what its
tables and comparisons mean, and the map records both (model.json ``machine_state``, the map
stored in a session likewise):

- ``compensation``: ``on`` (a re-check with the controller's tables active: the map is the
  residual of those tables, and tables made from it are increments to them), ``off`` (the
  machine before compensation) or ``not recorded`` (``volmap run --compensation on|off``, an
  imported table's ``# compensation:`` line; a map of an older volmap);
- ``thermal``: ``corrected`` true — the map is of the machine at 20 °C (ISO 1), corrected from
  the scales' temperature T ± u(T) with the expansion coefficient α ± u(α)
  (app/errormap/thermal.py) — or false: the machine at its temperature during the run, which is
  either recorded (the run's readings or an imported table's ``machine_temperature`` column:
  :func:`session_temperature`, the one record every stage uses) or not recorded. A model.json
  without ``machine_state`` (an older volmap) reads as "not recorded" for both.

Every text here is made from the validated fields (a fixed word, numbers), never from user
text, and is ASCII (every controller file takes it). Pure: no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from app.errors import InputError

AXES = ("X", "Y", "Z")
NOT_RECORDED = "not recorded"
COMPENSATION_STATES = ("on", "off", NOT_RECORDED)
INCREMENT_FLAG = "--increment"


@dataclass(frozen=True)
class Thermal:
    """The thermal basis of a map.

    Attributes
    ----------
    corrected : bool or None
        True: corrected to 20 °C; False: not corrected (the machine at its temperature during
        the run); None: not recorded (a map of an older volmap).
    temperature_c, temperature_u_c : dict of str to float, or None
        Corrected: the scales' temperatures and their u, °C / K. Not corrected: the machine
        temperature recorded with the readings (mean per axis, °C; u None), or None.
    expansion_ppm_per_k, expansion_u_ppm_per_k, correction_ppm : dict or None
        Corrected: α, u(α) (1e-6/K) and the correction −α(T − 20) (ppm), per axis.
    """

    corrected: bool | None
    temperature_c: dict[str, float] | None = None
    temperature_u_c: dict[str, float] | None = None
    expansion_ppm_per_k: dict[str, float] | None = None
    expansion_u_ppm_per_k: dict[str, float] | None = None
    correction_ppm: dict[str, float] | None = None

    def as_dict(self) -> dict:
        """model.json's ``machine_state.thermal``."""
        if self.corrected is None:
            return {"corrected": None}
        keys = ("temperature_c", "temperature_u_c", "expansion_ppm_per_k",
                "expansion_u_ppm_per_k", "correction_ppm")
        return {"corrected": self.corrected, "reference_temperature_c": 20.0,
                **{k: getattr(self, k) for k in keys if getattr(self, k) is not None}}

    @property
    def basis(self) -> str:
        """``20 C``, ``as measured`` or ``not recorded``: what compare matches."""
        return {True: "20 C", False: "as measured", None: NOT_RECORDED}[self.corrected]


@dataclass(frozen=True)
class MachineState:
    """What model.json's ``machine_state`` says (``compensation`` one of
    :data:`COMPENSATION_STATES`)."""

    compensation: str
    thermal: Thermal

    def as_dict(self) -> dict:
        return {"compensation": self.compensation, "thermal": self.thermal.as_dict()}


def compensation_of(value: object) -> str:
    """A session's ``compensation`` metadata as a state: ``on``, ``off`` or not recorded."""
    text = str(value or "").strip().lower()
    return text if text in ("on", "off") else NOT_RECORDED


def thermal_of(expansion, recorded: Mapping[str, float] | None = None) -> Thermal:
    """The thermal basis of a map made with ``expansion`` (an
    :class:`app.errormap.thermal.ScaleExpansion`, or None: not corrected) and the machine
    temperature recorded with the readings (°C per axis, or None)."""
    if expansion is None:
        return Thermal(False, dict(recorded) if recorded else None)
    d = expansion.as_dict()
    return Thermal(True, dict(d["temperature_c"]), dict(d["temperature_u_c"]),
                   dict(d["expansion_ppm_per_k"]), dict(d["expansion_u_ppm_per_k"]),
                   dict(d["correction_ppm"]))


#: The columns of a measurement table that hold the machine's (scales') temperature, °C.
MACHINE_TEMPERATURE_COLUMNS = ("machine_temperature", "scale_temperature")


TEMPERATURE_EVENT = "machine_temperature"
"""The journal event of one machine temperature reading (procedures/temperature.py)."""
TEMPERATURE_KEYS = ("machine_temperature_start_c", "machine_temperature_end_c",
                    "machine_temperature_mean_c", "machine_temperature_span_k",
                    "machine_temperature_readings", "machine_temperature_u_c",
                    "machine_temperature_source")
"""The session metadata a run's machine temperature readings make (:func:`temperature_metadata`)."""


def temperature_metadata(records) -> dict[str, object]:
    """The session metadata of the machine temperatures a run journaled: the first and last
    reading, their mean and span (max − min), °C / K, how many, the largest u a reading's source
    stated (K; "" when a reading had none of its own: typed), and the source(s); {} without
    any reading.

    Parameters
    ----------
    records : iterable of dict
        Journal records (:func:`app.journal.read_journal`); the ``machine_temperature``
        events with a ``temperature_c`` number count (a "not measured" one has null).
    """
    rows = [r for r in records if r.get("type") == "event" and r.get("kind") == TEMPERATURE_EVENT
            and isinstance(r.get("temperature_c"), int | float)
            and not isinstance(r.get("temperature_c"), bool)
            and math.isfinite(r["temperature_c"])]
    if not rows:
        return {}
    t = [float(r["temperature_c"]) for r in rows]
    us = [r.get("u_c") for r in rows]
    stated = all(isinstance(u, int | float) and math.isfinite(u) for u in us)
    sources = list(dict.fromkeys(str(r.get("source") or "not recorded") for r in rows))
    return dict(zip(TEMPERATURE_KEYS, (t[0], t[-1], sum(t) / len(t), max(t) - min(t), len(t),
                                       max(us) if stated else "", "; ".join(sources)),
                    strict=True))


@dataclass(frozen=True)
class RecordedTemperature:
    """The machine temperature a run recorded, from the session's metadata.

    Attributes
    ----------
    mean_c, start_c, end_c : float
        °C.
    span_k : float
        max − min of the readings, K.
    readings : int
    u_c : float or None
        The largest standard uncertainty a reading's source stated, K (None: typed values,
        which have none of their own).
    source : str
    """

    mean_c: float
    start_c: float
    end_c: float
    span_k: float
    readings: int
    u_c: float | None
    source: str

    @property
    def drift_u_k(self) -> float:
        """The drift's standard uncertainty, K: the temperature during the run anywhere in the
        span of the readings, rectangular (GUM 4.3.7: u = a/√3 for a half-width a = span/2)."""
        return self.span_k / math.sqrt(12.0)

    def u_mean_k(self, thermometer_u_c: float | None) -> float | None:
        """u of the mean as the scales' temperature, K: √(u_reading² + u_drift²), the
        reading's u shared by every reading (one sensor's calibration: it does not average
        out); None when no u of the readings is known (typed, no ``thermometer_u_c``)."""
        u = self.u_c if self.u_c is not None else thermometer_u_c
        return None if u is None else math.hypot(u, self.drift_u_k)


def recorded_of(metadata: Mapping[str, object]) -> RecordedTemperature | None:
    """The machine temperature a session's metadata records (None: none recorded)."""
    def number(key: str) -> float | None:
        try:
            v = float(str(metadata.get(key, "")))
        except ValueError:
            return None
        return v if math.isfinite(v) else None

    start, end, mean, span = (number(k) for k in TEMPERATURE_KEYS[:4])
    n = number("machine_temperature_readings")
    if None in (mean, start, end, span) or not n:
        return None
    return RecordedTemperature(mean, start, end, span, int(n),  # type: ignore[arg-type]
                               number("machine_temperature_u_c"),
                               str(metadata.get("machine_temperature_source", "")))


COLUMN_SOURCE = "the table's {} column"
"""The source of a machine temperature taken from an imported table's column (summary.json
``thermal.temperature_source.source``)."""
AGREE_K = 0.05
"""Largest difference of a table's machine temperature column mean from its
``# machine_temperature_mean_c:`` line, K, taken as the same record (the lines are written
to 1 mK; a column of the same readings rounded to 0.1 K differs by up to 0.05 K)."""


def recorded_of_columns(columns: Mapping[str, object],
                        metadata: Mapping[str, object] | None = None
                        ) -> RecordedTemperature | None:
    """The machine temperature an imported table's column records (the first of
    :data:`MACHINE_TEMPERATURE_COLUMNS` in ``columns`` holding finite numbers whose mean lies in
    −50 … 100 °C): first and last finite value, mean, span (max − min), count, the u of a
    ``# machine_temperature_u_c:`` line (None: not stated) and the column as its source."""
    import numpy as np

    u = None
    if metadata is not None:
        try:
            u = float(str(metadata.get("machine_temperature_u_c", "")))
        except ValueError:
            u = None
        u = u if u is not None and math.isfinite(u) and u >= 0 else None
    for name in MACHINE_TEMPERATURE_COLUMNS:
        if name not in columns:
            continue
        try:
            v = np.asarray(columns[name], dtype=float)
        except (TypeError, ValueError):
            continue
        v = v[np.isfinite(v)]
        if len(v) and -50 <= v.mean() <= 100:
            return RecordedTemperature(float(v.mean()), float(v[0]), float(v[-1]),
                                       float(v.max() - v.min()), len(v), u,
                                       COLUMN_SOURCE.format(name))
    return None


def session_temperature(metadata: Mapping[str, object], columns: Mapping[str, object] | None
                        ) -> tuple[RecordedTemperature | None, str]:
    """The session's machine temperature, one record for the map's correction, its U, the
    verdict, the machine state and the exports (review 3, finding 9): the run's readings
    (the session metadata :func:`temperature_metadata` wrote, or an imported table's
    ``# machine_temperature_*`` lines), else an imported table's ``machine_temperature`` /
    ``scale_temperature`` column (:func:`recorded_of_columns`). Returns (the record or None,
    a warning when both are there and their means differ by more than :data:`AGREE_K`; "")."""
    meta = recorded_of(metadata)
    column = recorded_of_columns(columns, metadata) if columns is not None else None
    if meta is None:
        return column, ""
    if column is not None and abs(column.mean_c - meta.mean_c) > AGREE_K:
        return meta, (f"machine temperature: {column.source} (mean {column.mean_c:.2f} °C) "
                      f"disagrees with the session's machine temperature record (mean "
                      f"{meta.mean_c:.2f} °C, {meta.source or 'source not recorded'}): the "
                      "record is used")
    return meta, ""


def state_of(data: Mapping, where: str = "") -> MachineState:
    """The machine state model.json ``data`` records; "not recorded" for a map without it.

    Raises
    ------
    InputError
        A ``machine_state`` that is not what volmap writes (one line naming the key).
    """
    raw = data.get("machine_state")
    if raw is None:
        return MachineState(NOT_RECORDED, Thermal(None))

    def bad(key: str, what: str) -> InputError:
        return InputError(f"machine_state.{key}: {what}", path=where or None)

    if not isinstance(raw, Mapping):
        raise bad("", "must be a table")
    comp = raw.get("compensation", NOT_RECORDED)
    if comp not in COMPENSATION_STATES:
        raise bad("compensation", "must be 'on', 'off' or 'not recorded'")
    th = raw.get("thermal") or {"corrected": None}
    if not isinstance(th, Mapping) or th.get("corrected") not in (True, False, None):
        raise bad("thermal.corrected", "must be true, false or null")

    def axes(key: str, lo: float, hi: float) -> dict[str, float] | None:
        v = th.get(key)
        if v is None:
            return None
        if not isinstance(v, Mapping) or set(v) != set(AXES) or not all(
                isinstance(v[a], int | float) and not isinstance(v[a], bool)
                and math.isfinite(v[a]) and lo <= v[a] <= hi for a in AXES):
            raise bad(f"thermal.{key}", f"must give X, Y and Z, each a number in {lo:g} … "
                      f"{hi:g}")
        return {a: float(v[a]) for a in AXES}

    thermal = Thermal(th.get("corrected"), axes("temperature_c", -50, 100),
                      axes("temperature_u_c", 0, 100), axes("expansion_ppm_per_k", -100, 200),
                      axes("expansion_u_ppm_per_k", 0, 200), axes("correction_ppm", -1e4, 1e4))
    if thermal.corrected and None in (thermal.temperature_c, thermal.expansion_ppm_per_k,
                                      thermal.correction_ppm):
        raise bad("thermal", "a corrected map must state temperature_c, expansion_ppm_per_k "
                  "and correction_ppm")
    return MachineState(comp, thermal)


def _per_axis(v: Mapping[str, float], digits: str, unit: str) -> str:
    values = [v[a] for a in AXES]
    if max(values) - min(values) < 1e-12:
        return f"{values[0]:{digits}} {unit}"
    return ", ".join(f"{a} {v[a]:{digits}}" for a in AXES) + f" {unit}"


def thermal_text(t: Thermal, deg: str = "C") -> str:
    """One sentence: which temperature the map (and tables made from it) describes (ASCII with
    the default ``deg``; the HTML report passes "°C")."""
    pm = "+-" if deg == "C" else "±"
    if t.corrected:
        u = (f" {pm} {_per_axis(t.temperature_u_c, '.2g', 'K')}" if t.temperature_u_c else "")
        ua = (f" {pm} {_per_axis(t.expansion_u_ppm_per_k, '.3g', 'ppm/K')}"
              if t.expansion_u_ppm_per_k else "")
        return (f"the machine at 20 {deg} (ISO 1): corrected from scales at "
                f"{_per_axis(t.temperature_c, '.2f', deg)}{u} with expansion "
                f"{_per_axis(t.expansion_ppm_per_k, '.3g', 'ppm/K')}{ua} (correction "
                f"{_per_axis(t.correction_ppm, '+.3g', 'ppm')} of the positions from the "
                "reference)")
    if t.corrected is False and t.temperature_c:
        return ("the machine at its temperature during the run, "
                f"{_per_axis(t.temperature_c, '.2f', deg)} (recorded with the readings), NOT "
                f"corrected to 20 {deg}")
    if t.corrected is False:
        return ("the machine at its temperature during the run (not recorded), not corrected "
                f"to 20 {deg}")
    return "thermal basis not recorded (a map of an older volmap)"


#: What each controller's own temperature compensation is, by volmap's docs/export-*.md: none
#: of them describes one, so volmap neither writes nor sets it.
CONTROLLERS = {"linuxcnc": "LinuxCNC", "sinumerik": "SINUMERIK", "heidenhain": "HEIDENHAIN",
               "fanuc": "FANUC", "isg": "ISG", "grid": "the grid's consumer"}


def thermal_note(t: Thermal, fmt: str) -> str:
    """The export header's thermal statement (finding 3): the basis, and what it means on the
    machine and for the controller's own temperature compensation."""
    who = CONTROLLERS.get(fmt, fmt)
    own = (f"volmap writes and sets no temperature compensation of {who} "
           f"(docs/export-{'grid-isg' if fmt in ('grid', 'isg') else fmt}.md describes none)")
    if t.corrected:
        return (f"THERMAL BASIS: tables of {thermal_text(t)}; on the machine at a scale "
                "temperature T they leave its scales' expansion alpha (T - 20 C) in true "
                "length unless the controller's own temperature compensation corrects it; "
                + own)
    if t.corrected is False:
        return (f"THERMAL BASIS: tables of {thermal_text(t)}: they hold the scales' expansion "
                "at that temperature; at another temperature, or with the controller's own "
                "temperature compensation active, they are off by alpha dT; " + own)
    return (f"THERMAL BASIS: {thermal_text(t)}: the tables hold the machine at whatever "
            "temperature it was measured at; " + own)


INCREMENT_NOTE = ("EXPORTED WITH --increment: INCREMENTS TO THE TABLES ACTIVE DURING THE "
                  "RE-CHECK (the map was measured with the controller's compensation on): "
                  "add them to those tables, do not load them in their place")


def compensation_check(state: MachineState, fmt: str, increment: bool, source: str) -> str:
    """Refuse the export of a re-check (compensation ``on``) unless ``--increment``, or return
    the header note ("" without ``increment``; with it for a map that does not record the
    state, the user's word is taken; refused for ``off``).

    Raises
    ------
    InputError
        ``on`` without ``increment`` (one line naming the flag, exit status 2).
    """
    if state.compensation == "on":
        if increment:
            return INCREMENT_NOTE
        raise InputError("was measured with the controller's compensation on (a re-check): "
                         f"--format {fmt} tables of it would be increments to the tables "
                         "active then, and loaded in their place they remove that "
                         f"compensation; give {INCREMENT_FLAG} to write them as increments "
                         "(the headers say so); nothing written", source)
    if increment and state.compensation == "off":
        raise InputError(f"{INCREMENT_FLAG} applies to a map measured with the controller's "
                         "compensation on; this one records it off", source)
    return INCREMENT_NOTE if increment else ""


def compensation_warning(state: MachineState) -> str:
    """The warning line of an export whose map does not record the compensation state."""
    if state.compensation != NOT_RECORDED:
        return ""
    return ("warning: the map does not record whether the controller's compensation was on "
            "when it was measured (volmap run --compensation on|off): if it was, these tables "
            "are increments to the tables active then, not tables to load in their place")


def compensation_statement(state: MachineState, increment_note: str = "") -> str:
    """README.txt's statement of the compensation state the map was measured in."""
    if increment_note:
        return increment_note
    if state.compensation == "off":
        return ("COMPENSATION STATE: the map was measured with the controller's compensation "
                "off (recorded): these tables are the whole compensation and replace the "
                "tables loaded before, not add to them")
    return "COMPENSATION STATE: " + compensation_warning(state).removeprefix("warning: ")


def compensation_text(state: str) -> str:
    """A few words for a console line and compare's JSON."""
    return {"on": "compensation on (a re-check)", "off": "compensation off",
            NOT_RECORDED: "compensation not recorded"}[state]


__all__ = [
    "COMPENSATION_STATES",
    "INCREMENT_FLAG",
    "NOT_RECORDED",
    "MachineState",
    "RecordedTemperature",
    "Thermal",
    "compensation_check",
    "compensation_of",
    "compensation_statement",
    "compensation_text",
    "compensation_warning",
    "recorded_of",
    "recorded_of_columns",
    "session_temperature",
    "state_of",
    "temperature_metadata",
    "thermal_note",
    "thermal_of",
    "thermal_text",
]
