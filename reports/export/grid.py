"""Generic volumetric grid: correction vectors on a regular grid over the travel (CSV and JSON).

The correction is −error = −(actual − nominal) of the reflector with the map's tool offset: a
controller that commands ``nominal + correction(nominal)`` puts the reflector on the nominal
position (to first order). Format and conventions: docs/export-grid-isg.md.

CSV (``grid.csv``)::

    # format: volmap-grid 1
    # machine: …
    # units: mm
    # sign: correction = -(actual - nominal); command nominal + correction
    # tool_offset: tx,ty,tz
    # nodes: nx,ny,nz
    # order: x slowest, z fastest (correction[ix, iy, iz])
    x,y,z,dx,dy,dz
    …

JSON (``grid.json``): the same keys, ``axes`` {"x": [...], "y": [...], "z": [...]} and
``correction`` nested lists of shape (nx, ny, nz, 3).
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from reports.export.base import AXES, STATE_NOTES, CompensationInput, ExportError, override_note

FORMAT = "volmap-grid"
VERSION = 1
SIGN = "correction = -(actual - nominal); command nominal + correction"
CSV_NAME = "grid.csv"
JSON_NAME = "grid.json"
#: More nodes than this is refused (pass a coarser ``spacing``): the CSV would pass 100 MB.
MAX_NODES = 2_000_000
COLUMNS = ("x", "y", "z", "dx", "dy", "dz")
#: Largest |correction| component accepted, mm (as the ISG, LinuxCNC, SINUMERIK and HEIDENHAIN
#: writers refuse beyond 1 mm).
MAX_CORRECTION_MM = 1.0


class GridFormatError(ValueError):
    """A grid file that is not a valid volmap grid (the message names file and line)."""


@dataclass(frozen=True)
class Grid:
    """A correction grid.

    Attributes
    ----------
    x, y, z : (n,) float
        Node coordinates of each axis, strictly increasing, mm (machine commanded frame).
    correction : (nx, ny, nz, 3) float
        Correction vector (dx, dy, dz) = −error at each node, mm.
    tool_offset : (3,) float
        The reflector/tool offset the grid is for, mm.
    machine : str
    meta : dict of str to str
        Every metadata key as read (CSV ``# key: value`` lines, JSON top-level strings).
    """

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    correction: np.ndarray
    tool_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    machine: str = ""
    meta: dict[str, str] = field(default_factory=dict)

    @property
    def axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.x, self.y, self.z

    @property
    def shape(self) -> tuple[int, int, int]:
        return (self.x.size, self.y.size, self.z.size)

    def nodes(self) -> np.ndarray:
        """Every node, (nx·ny·nz, 3) mm, in file order (x slowest, z fastest)."""
        gx, gy, gz = np.meshgrid(self.x, self.y, self.z, indexing="ij")
        return np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1)


def grid_axes(inp: CompensationInput, spacing: float | Mapping[str, float] | None = None
              ) -> dict[str, np.ndarray]:
    """Node coordinates of each axis: the travel at ``spacing`` (default: the pitch), mm.

    ``spacing`` is one number for every axis or ``{"X": …, "Y": …, "Z": …}``; the travel is
    divided into the nearest whole number of equal steps (as :meth:`CompensationInput.positions`).
    """
    out: dict[str, np.ndarray] = {}
    for axis in AXES:
        if spacing is None:
            step = float(inp.pitch[axis])
        elif isinstance(spacing, Mapping):
            if axis not in spacing:
                raise ExportError(f"spacing: missing axis {axis}")
            step = spacing[axis]
        else:
            step = spacing
        if isinstance(step, bool) or not isinstance(step, int | float | np.floating | np.integer):
            raise ExportError(f"spacing {axis}: must be a number of mm, not {step!r}")
        step = float(step)
        if not (math.isfinite(step) and step > 0):
            raise ExportError(f"spacing {axis}: must be a positive number of mm, not {step!r}")
        lo, hi = (float(v) for v in inp.travel[axis])
        n = max(1, round((hi - lo) / step))
        out[axis] = np.linspace(lo, hi, n + 1)
    return out


def build_grid(inp: CompensationInput, spacing: float | Mapping[str, float] | None = None,
               *, max_nodes: int = MAX_NODES, max_correction: float = MAX_CORRECTION_MM,
               extrapolation: str = "hold") -> Grid:
    """The correction grid of ``inp`` (−volumetric error at every node), without writing.

    ``extrapolation="hold"`` (default): a node beyond the map's measured range
    (``inp.measured_range``) takes the correction of the nearest point of the measured box
    (the edge value); ``"model"``: the model's extrapolation.
    """
    axes = grid_axes(inp, spacing)
    count = math.prod(a.size for a in axes.values())
    if count > max_nodes:
        shape = " x ".join(str(a.size) for a in axes.values())
        raise ExportError(f"grid of {shape} = {count} nodes is more than {max_nodes}: pass a "
                          "coarser spacing")
    t = np.asarray(inp.tool_offset, dtype=float).reshape(3)
    if not np.all(np.isfinite(t)):
        raise ExportError(f"tool offset {tuple(float(v) for v in t)} is not finite")
    gx, gy, gz = np.meshgrid(axes["X"], axes["Y"], axes["Z"], indexing="ij")
    nodes = np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1)
    if extrapolation not in ("hold", "model"):
        raise ExportError(f"extrapolation must be 'hold' or 'model', not {extrapolation!r}")
    at = nodes
    if extrapolation == "hold" and inp.measured_range:
        box = np.array([inp.measured_range.get(a, inp.travel[a]) for a in AXES], dtype=float)
        at = np.clip(nodes, box[:, 0], box[:, 1])
    error = np.asarray(inp.volumetric(at, t), dtype=float)
    if error.shape != nodes.shape:
        raise ExportError(f"volumetric() returned shape {error.shape}, expected {nodes.shape}")
    bad = ~np.all(np.isfinite(error), axis=1)
    if bad.any():
        p = nodes[int(np.argmax(bad))]
        raise ExportError(f"volumetric error at ({p[0]:g}, {p[1]:g}, {p[2]:g}) mm is not finite")
    size = np.abs(error).max(axis=1)
    if (size > max_correction).any():
        i = int(np.argmax(size))
        p = nodes[i]
        raise ExportError(f"volumetric error {size[i]:.6g} mm at ({p[0]:g}, {p[1]:g}, {p[2]:g}) "
                          f"mm is beyond volmap's sanity limit of {max_correction:g} mm "
                          "(units? a bad fit?)")
    correction = (-error).reshape(*gx.shape, 3)
    return Grid(axes["X"], axes["Y"], axes["Z"], correction, tuple(float(v) for v in t),
                inp.machine_name)


def write_grid(inp: CompensationInput, out_dir: str | Path,
               spacing: float | Mapping[str, float] | None = None, *,
               max_nodes: int = MAX_NODES,
               max_correction: float = MAX_CORRECTION_MM,
               extrapolation: str = "hold") -> list[Path]:
    """Write ``grid.csv`` and ``grid.json`` (corrections, mm) into ``out_dir``.

    Parameters
    ----------
    inp : CompensationInput
    out_dir : path
        Created if missing.
    spacing : float or mapping, optional
        Node spacing, mm (default: the compensation pitch of each axis).
    max_nodes : int
        Refuse larger grids (ExportError).
    max_correction : float
        Refuse a correction component beyond this, mm (volmap's sanity limit, like the other
        writers': a machine is not 1 mm out; such a map has wrong units or a bad fit).
    extrapolation : {"hold", "model"}
        Beyond the measured range: the edge value (default) or the model's extrapolation
        (:func:`build_grid`).

    Returns
    -------
    list of Path
        ``[grid.csv, grid.json]``.
    """
    grid = build_grid(inp, spacing, max_nodes=max_nodes, max_correction=max_correction,
                      extrapolation=extrapolation)
    meta = _meta(grid, inp)
    if inp.measured_range:  # which nodes are measured and which hold the edge value
        meta["measured_range"] = "; ".join(f"{a} {lo:g}..{hi:g}"
                                           for a, (lo, hi) in inp.measured_range.items())
        meta["beyond_measured"] = ("edge value held (nearest point of the measured range)"
                                   if extrapolation == "hold" else "the model's extrapolation")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    csv_path, json_path = out / CSV_NAME, out / JSON_NAME
    csv_path.write_text(_csv_text(grid, meta), encoding="utf-8", newline="")
    json_path.write_text(_json_text(grid, meta), encoding="utf-8", newline="\n")
    return [csv_path, json_path]


def _meta(grid: Grid, inp: CompensationInput) -> dict[str, str]:
    t = grid.tool_offset
    return {
        "format": f"{FORMAT} {VERSION}",
        "machine": inp.machine_name,
        "units": "mm",
        "sign": SIGN,
        "tool_offset": f"{t[0]!r},{t[1]!r},{t[2]!r}",
        "nodes": ",".join(str(n) for n in grid.shape),
        "order": "x slowest, z fastest (correction[ix, iy, iz])",
        "tool_chain": "".join(inp.tool_chain),
        "work_chain": "".join(inp.work_chain),
        "written": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        **({"override": override_note(inp)} if override_note(inp) else {}),
        **{k: str(inp.notes[k]) for k in STATE_NOTES if inp.notes.get(k)},
    }


def _csv_text(grid: Grid, meta: Mapping[str, str]) -> str:
    buf = io.StringIO()
    for key, value in meta.items():
        buf.write(f"# {key}: {' '.join(str(value).split())}\n")
    buf.write(",".join(COLUMNS) + "\n")
    nodes = grid.nodes()
    corr = grid.correction.reshape(-1, 3)
    for p, c in zip(nodes, corr, strict=True):
        buf.write(",".join(format(float(v), ".12g") for v in (*p, *c)) + "\n")
    return buf.getvalue()


def _json_text(grid: Grid, meta: Mapping[str, str]) -> str:
    doc = {
        "format": FORMAT,
        "version": VERSION,
        "machine": meta["machine"],
        "units": "mm",
        "sign": SIGN,
        "tool_offset": list(grid.tool_offset),
        "tool_chain": meta["tool_chain"],
        "work_chain": meta["work_chain"],
        "written": meta["written"],
        **{k: meta[k] for k in ("measured_range", "beyond_measured", "override",
                                    *STATE_NOTES) if k in meta},
        "axes": {"x": grid.x.tolist(), "y": grid.y.tolist(), "z": grid.z.tolist()},
        "shape": [*grid.shape, 3],
        "correction": grid.correction.tolist(),
    }
    return json.dumps(doc, indent=None, separators=(",", ":")) + "\n"


# ---------------------------------------------------------------- reading


def read_grid(path: str | Path) -> Grid:
    """Read a ``grid.csv`` or ``grid.json`` written by :func:`write_grid`.

    Raises
    ------
    GridFormatError
        Not a volmap grid, a missing or non-finite value, nodes that do not form a complete
        regular grid (the message names the file and, for CSV, the line).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise GridFormatError(f"{path}: cannot read: {exc}") from None
    if path.suffix.lower() == ".json" or text.lstrip().startswith("{"):
        return _read_json(path, text)
    return _read_csv(path, text)


def _read_json(path: Path, text: str) -> Grid:
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise GridFormatError(f"{path}, line {exc.lineno}: not valid JSON: {exc.msg}") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise GridFormatError(f"{path}: not a {FORMAT} file (format key)")
    if doc.get("version") != VERSION:
        raise GridFormatError(f"{path}: {FORMAT} version {doc.get('version')!r} (expected "
                              f"{VERSION})")
    _check_units(path, doc.get("units"), doc.get("sign"))
    try:
        axes = [np.asarray(doc["axes"][k], dtype=float) for k in ("x", "y", "z")]
        corr = np.asarray(doc["correction"], dtype=float)
        t = tuple(float(v) for v in doc.get("tool_offset", (0.0, 0.0, 0.0)))
    except (KeyError, TypeError, ValueError) as exc:
        raise GridFormatError(f"{path}: missing or malformed axes/correction ({exc})") from None
    for name, a in zip("xyz", axes, strict=True):
        _check_axis(path, name, a)
    shape = (*(a.size for a in axes), 3)
    if corr.shape != shape:
        raise GridFormatError(f"{path}: correction has shape {corr.shape}, axes need {shape}")
    if not np.all(np.isfinite(corr)) or len(t) != 3 or not all(map(math.isfinite, t)):
        raise GridFormatError(f"{path}: correction or tool_offset not finite")
    meta = {k: str(v) for k, v in doc.items() if isinstance(v, str | int | float)}
    return Grid(*axes, corr, t, str(doc.get("machine", "")), meta)


def _read_csv(path: Path, text: str) -> Grid:
    meta: dict[str, str] = {}
    lines = text.splitlines()
    i = 0
    while i < len(lines) and (lines[i].startswith("#") or not lines[i].strip()):
        line = lines[i].lstrip("#").strip()
        if line:
            key, sep, value = line.partition(":")
            if sep:
                meta[key.strip()] = value.strip()
        i += 1
    if meta.get("format", "").split()[:1] != [FORMAT]:
        raise GridFormatError(f"{path}: not a {FORMAT} file (no '# format: {FORMAT} …' line)")
    if meta["format"].split()[1:] != [str(VERSION)]:
        raise GridFormatError(f"{path}: {meta['format']!r} (expected '{FORMAT} {VERSION}')")
    _check_units(path, meta.get("units"), meta.get("sign"))
    if i >= len(lines):
        raise GridFormatError(f"{path}: no header row")
    reader = csv.reader(lines[i:])
    header = [h.strip() for h in next(reader)]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise GridFormatError(f"{path}, line {i + 1}: header lacks {', '.join(missing)}")
    cols = [header.index(c) for c in COLUMNS]
    rows = []
    for k, row in enumerate(reader):
        number = i + 2 + k
        if not row or not "".join(row).strip():
            continue
        try:
            values = [float(row[c]) for c in cols]
        except (IndexError, ValueError):
            raise GridFormatError(f"{path}, line {number}: expected numbers in "
                                  f"{', '.join(COLUMNS)}") from None
        if not all(map(math.isfinite, values)):
            raise GridFormatError(f"{path}, line {number}: value not finite")
        rows.append(values)
    if not rows:
        raise GridFormatError(f"{path}: no data rows")
    data = np.array(rows)
    axes = [np.unique(data[:, j]) for j in range(3)]
    shape = tuple(a.size for a in axes)
    if math.prod(shape) != len(data):
        raise GridFormatError(f"{path}: {len(data)} rows do not form a complete "
                              f"{' x '.join(map(str, shape))} grid")
    idx = [np.searchsorted(a, data[:, j]) for j, a in enumerate(axes)]
    flat = np.ravel_multi_index(idx, shape)
    if np.unique(flat).size != flat.size:
        raise GridFormatError(f"{path}: a node appears twice")
    corr = np.empty((*shape, 3))
    corr.reshape(-1, 3)[flat] = data[:, 3:]
    for name, a in zip("xyz", axes, strict=True):
        _check_axis(path, name, a)
    try:
        t = tuple(float(v) for v in meta.get("tool_offset", "0,0,0").split(","))
    except ValueError:
        raise GridFormatError(f"{path}: tool_offset {meta.get('tool_offset')!r} is not "
                              "x,y,z") from None
    if len(t) != 3 or not all(map(math.isfinite, t)):
        raise GridFormatError(f"{path}: tool_offset {meta.get('tool_offset')!r} is not x,y,z")
    return Grid(*axes, corr, t, meta.get("machine", ""), meta)


def _check_units(path: Path, units: object, sign: object) -> None:
    if units != "mm":
        raise GridFormatError(f"{path}: units {units!r}, expected 'mm'")
    if not isinstance(sign, str) or not sign.startswith("correction"):
        raise GridFormatError(f"{path}: sign {sign!r}: expected corrections")


def _check_axis(path: Path, name: str, a: np.ndarray) -> None:
    if a.ndim != 1 or a.size < 1 or not np.all(np.isfinite(a)) or np.any(np.diff(a) <= 0):
        raise GridFormatError(f"{path}: axis {name} must be finite and strictly increasing")
