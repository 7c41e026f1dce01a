"""From an identified error map to what the controller writers need (reports/export)."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from app.errormap.identify import ErrorMap
from app.errormap.io import read_model
from app.errormap.model import AXES, COMPONENTS
from app.errors import InputError
from app.paths import check_input

FORMATS = ("linuxcnc", "sinumerik", "heidenhain", "isg", "grid", "fanuc")


def load_map(path: Path) -> tuple[ErrorMap, dict]:
    """The error map of a model.json, or the one ``volmap map SESSION`` stored in a session."""
    check_input(path)
    with open(path, "rb") as f:
        is_session = f.read(8) == b"\x89HDF\r\n\x1a\n"
    if not is_session:
        return read_model(path)
    from app.session import read_session

    stored = read_session(path)  # a damaged file is refused in one line
    text = stored.results["map"].arrays.get("model_json") if "map" in stored.results else None
    if not isinstance(text, str):
        raise InputError("the session has no error map yet: run volmap map SESSION first",
                         path=str(path))
    with tempfile.TemporaryDirectory(prefix="volmap-") as folder:  # not beside a read-only input
        tmp = Path(folder) / f"{Path(path).name}.model.json"
        tmp.write_text(text, encoding="utf-8")
        try:
            return read_model(tmp)
        except InputError as exc:
            raise InputError(f"its error map: {exc.message}", path=str(path)) from None


def compensation_input(m: ErrorMap, data: dict, pitch: dict[str, float],
                       tool_offset=(0.0, 0.0, 0.0)):
    """The CompensationInput of reports.export.base for this map, sampled at ``pitch``."""
    from reports.export.base import CompensationInput

    rows = []
    kin = m.kinematics
    for a in AXES:
        lo, hi = kin.travel[a]
        q = np.linspace(lo, hi, round((hi - lo) / pitch[a]) + 1)
        for name in (c for c in COMPONENTS if c[2] == a):
            value, u = m.component(name, q)
            rows += [(a, qi, name, vi, ui) for qi, vi, ui in zip(q, value, u, strict=True)]
    components = pd.DataFrame(rows, columns=["axis", "position", "component", "value", "u"])
    return CompensationInput(
        machine_name=str(data.get("machine", "")), travel=dict(kin.travel), pitch=dict(pitch),
        tool_chain=kin.tool_chain, work_chain=kin.work_chain, components=components,
        squareness={s: m.scalar(s)[0] for s in ("EC0Y", "EB0Z", "EA0Z")},
        volumetric=MapError(m), tool_offset=tuple(float(v) for v in tool_offset),
        notes={"fit": json.dumps(data.get("fit", {})), "fixed": json.dumps(m.fixed)},
        measured_range=_measured_range(data),
        reference={a: float(r) for a, r in zip(AXES, kin.reference, strict=True)})


class MapError:
    """``CompensationInput.volumetric`` of a map: ``m.error(p, t)``, and the map's
    :func:`~app.errormap.memo.fingerprint` (by which reports/export/tables.py keeps the fits
    it made of this map)."""

    def __init__(self, m: ErrorMap) -> None:
        self.model = m

    def __call__(self, p: np.ndarray, t: np.ndarray) -> np.ndarray:
        return self.model.error(p, t)

    @property
    def fingerprint(self) -> str:
        from app.errormap.memo import fingerprint

        return fingerprint(self.model)


def _measured_range(data: dict) -> dict[str, tuple[float, float]] | None:
    rng = data.get("measured_range_mm")
    if not rng:
        return None
    return {a: (float(rng[a][0]), float(rng[a][1])) for a in AXES}


def write(fmt: str, inp, out_dir: Path, options: dict | None = None) -> list[Path]:
    """Write ``inp`` in controller format ``fmt`` (one of FORMATS) into ``out_dir``.

    ``options``: keyword arguments of the format's writer (linuxcnc: ``kinematics``, ``scale``;
    defaults trivkins and the scale in the tables, docs/export-linuxcnc.md; the 1-D tables:
    ``tables``, ``extrapolation``; the settings of app/export_settings.py).
    """
    options = dict(options or {})
    if fmt == "linuxcnc":
        from reports.export.linuxcnc import write_linuxcnc

        return write_linuxcnc(inp, out_dir, **options)
    if fmt == "isg" and (other := sorted(set(options) - {"extrapolation"})):
        raise ValueError(f"--format {fmt} takes no options {other}")
    if fmt == "sinumerik":
        from reports.export.sinumerik import write_sinumerik as writer
    elif fmt == "heidenhain":
        from reports.export.heidenhain import write_heidenhain as writer
    elif fmt == "isg":
        from reports.export.isg import write_isg as writer
    elif fmt == "fanuc":
        from reports.export.fanuc import write_fanuc as writer
    else:
        from reports.export.grid import write_grid as writer
    return writer(inp, out_dir, **options)


def map_text(path: Path) -> str:
    """The model.json text of the map ``path`` names (a model.json, or the one stored in a
    session), as :func:`load_map` reads it; what README.txt's SHA-256 is of."""
    with open(path, "rb") as f:
        raw = f.read()
    if raw[:8] != b"\x89HDF\r\n\x1a\n":
        return raw.decode("utf-8", errors="replace")
    from app.session import read_session

    stored = read_session(path)
    text = stored.results["map"].arrays.get("model_json") if "map" in stored.results else None
    return text if isinstance(text, str) else ""


def provenance_of(source: Path, options: list[str], state_lines: list[str], map_u: str = ""):
    """README.txt's :class:`reports.export.readme.Provenance` of an export of ``source``: the
    map's SHA-256, the session's metadata (a session; a model.json names none), the date,
    volmap's version and commit."""
    import hashlib
    from datetime import UTC, datetime

    from app.provenance import software_identity
    from reports.export.readme import SESSION_KEYS, Provenance

    session: dict[str, str] = {}
    with open(source, "rb") as f:
        if f.read(8) == b"\x89HDF\r\n\x1a\n":
            from app.session import read_session
            from app.tracker_calibration import calibration

            stored = read_session(source)
            meta = stored.metadata
            session = {k: str(meta[k]) for k in SESSION_KEYS if meta.get(k)}
            session["tracker_calibration"] = calibration(meta, stored.plan_text or "").text()
        else:  # a model.json: the session its summary.json beside it names, if any
            session = _summary_input(Path(source).with_name("summary.json"))
    text = map_text(source)
    ident = software_identity()
    return Provenance(
        source=str(source),
        map_sha256=hashlib.sha256(text.encode("utf-8")).hexdigest() if text else "",
        session=session, options=list(options),
        written=datetime.now(UTC).strftime("%Y-%m-%d %H:%M:%S UTC"),
        software=f"{ident['software']} (commit {ident['software_commit']})",
        state=list(state_lines), map_u=map_u)


def _summary_input(path: Path) -> dict[str, str]:
    """``{"input": …, "tracker_calibration": …}`` of the map's summary.json (what ``volmap
    map`` was run on, the tracker's certificate as it read it), or {}."""
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
        value = summary.get("input")
        record = summary.get("tracker_calibration")
    except (OSError, ValueError, AttributeError):
        return {}
    out = {"input": f"{value} (named by {path.name} beside the map)"} if value else {}
    if isinstance(record, dict) and record.get("text"):  # the map's record (finding 8)
        out["tracker_calibration"] = str(record["text"])
    return out


def write_export(fmt: str, inp, out_dir: Path, options: dict | None, provenance,
                 said: dict | None = None) -> list[Path]:
    """:func:`write` and the folder's README.txt (reports/export/readme.py): what every export
    folder holds. ``said``: reports/export/stated.stated of the 1-D tables, stated_isg of ISG
    (computed here when None); grid and ISG get their one-node test
    (reports/export/sign.volumetric_check)."""
    from reports.export.readme import README_NAME, readme_text
    from reports.export.sign import volumetric_check
    from reports.export.tables import TABLE_FORMATS

    written = write(fmt, inp, out_dir, options)
    extra: list[str] = []
    if fmt in TABLE_FORMATS:
        if said is None:
            from reports.export.stated import stated

            said = stated(inp, fmt, options)
    else:
        if fmt != "isg":
            said = None
        elif said is None:
            from reports.export.stated import stated_isg

            said = stated_isg(inp, str(dict(options or {}).get("extrapolation", "hold")))
        extra = [f"volumetric tables: the map's {'error' if fmt == 'isg' else 'correction'} at "
                 "the nodes of the files over the travel, at the tool offset above; between "
                 "the nodes the controller interpolates (what is left there is the "
                 "interpolation error, and the model's own error, its U); beyond the measured "
                 "range: as the files' headers state.",
                 *volumetric_check(inp, fmt)]
    path = Path(out_dir) / README_NAME
    path.write_text(readme_text(inp, fmt, [p.name for p in written], provenance, said, extra),
                    encoding="utf-8", newline="\n")
    return [*written, path]
