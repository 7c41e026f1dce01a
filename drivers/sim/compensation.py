"""The simulated controller's compensation: load an exported ``grid`` or ``linuxcnc`` set and
apply it, so the loop closes (map → export → re-measure with the compensation active).

A compensated controller drives its axes to ``commanded + correction(commanded)``; the reflector
then ends at ``nominal + residual error``. Its position display (the scales as the controller
reports them, the Modbus ACTUAL registers) stays the nominal, commanded position: LinuxCNC
subtracts the trim from the motor feedback (``joint_pos_fb = motor_pos_fb − backlash_filt``),
Beckhoff's leadscrew compensation "is cancelled by computation for the measured actual position
values". See docs/export-linuxcnc.md and docs/export-grid-isg.md.

This module reads the files with its own parsers, the way the controller would (it does not
import the writers in ``reports``):

- ``grid`` (``grid.csv`` / ``grid.json``): trilinear interpolation of the correction vectors;
  outside the grid the nearest face value holds.
- ``linuxcnc`` (``ini-snippet.ini`` or its directory): ``[JOINT_n]COMP_FILE`` tables read by
  LinuxCNC's rules (:func:`read_comp_file`, in drivers/linuxcnc_files.py), the matrixkins (or
  volmapkins) matrix from the ``[HAL]HALFILE`` ``setp matrixkins.C_..`` lines; joint = C·p,
  trim interpolated per joint at the joint's commanded position as ``compute_screw_comp`` does
  (forward table while moving up, reverse while moving down), axes driven to joint + trim.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

# LinuxCNC's files, read by LinuxCNC's rules (the names are this module's too: the simulated
# controller's callers read them here)
from drivers.linuxcnc_files import EMCMOT_COMP_SIZE as EMCMOT_COMP_SIZE
from drivers.linuxcnc_files import LINELEN as LINELEN
from drivers.linuxcnc_files import MATRIX_KINEMATICS as MATRIX_KINEMATICS
from drivers.linuxcnc_files import CompTable as CompTable
from drivers.linuxcnc_files import LinuxCNCCompensation as LinuxCNCCompensation
from drivers.linuxcnc_files import fgets_lines as fgets_lines
from drivers.linuxcnc_files import read_comp_file as read_comp_file
from drivers.linuxcnc_files import read_ini as read_ini
from drivers.linuxcnc_files import read_linuxcnc as read_linuxcnc
from drivers.linuxcnc_files import read_matrixkins as read_matrixkins
from drivers.linuxcnc_files import sscanf_doubles as sscanf_doubles

AXES = ("X", "Y", "Z")


class Compensation(Protocol):
    """What :class:`~drivers.sim.machine_model.MachineSim` applies."""

    kind: str

    def correction(self, commanded: np.ndarray, direction: np.ndarray | None = None
                   ) -> np.ndarray:
        """Axis position minus commanded position, (n, 3) mm, at commanded (n, 3) mm.

        ``direction`` (3,): the sign of each axis's current or last motion (LinuxCNC's
        forward/reverse tables); None: forward.
        """
        ...


# ====================================================================== grid


@dataclass(frozen=True)
class GridCompensation:
    """Trilinear interpolation of a correction grid (mm)."""

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    values: np.ndarray  # (nx, ny, nz, 3)
    tool_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    source: str = ""
    kind: str = "grid"

    def correction(self, commanded: np.ndarray, direction: np.ndarray | None = None
                   ) -> np.ndarray:
        p = np.atleast_2d(np.asarray(commanded, dtype=float))
        idx, frac = [], []
        for j, ax in enumerate((self.x, self.y, self.z)):
            if ax.size == 1:
                idx.append(np.zeros(len(p), dtype=int))
                frac.append(np.zeros(len(p)))
                continue
            v = np.clip(p[:, j], ax[0], ax[-1])
            i = np.clip(np.searchsorted(ax, v, side="right") - 1, 0, ax.size - 2)
            idx.append(i)
            frac.append((v - ax[i]) / (ax[i + 1] - ax[i]))
        out = np.zeros((len(p), 3))
        shape = self.values.shape[:3]
        for corner in range(8):
            bits = [(corner >> k) & 1 for k in range(3)]
            weight = np.ones(len(p))
            take = []
            for k in range(3):
                upper = min(1, shape[k] - 1) * bits[k]
                take.append(idx[k] + upper)
                weight = weight * (frac[k] if bits[k] else 1.0 - frac[k])
            out += weight[:, None] * self.values[take[0], take[1], take[2]]
        return out


def read_grid_file(path: str | Path) -> GridCompensation:
    """Read ``grid.csv`` or ``grid.json`` (docs/export-grid-isg.md), checking units and sign.

    Raises
    ------
    ValueError
        Not a volmap correction grid, or not a complete regular grid of finite values.
    """
    path = Path(path)
    text = path.read_text(encoding="utf-8")
    if path.suffix.lower() == ".json" or text.lstrip().startswith("{"):
        doc = json.loads(text)
        if doc.get("format") != "volmap-grid" or doc.get("units") != "mm":
            raise ValueError(f"{path}: not a volmap-grid file in mm")
        if not str(doc.get("sign", "")).startswith("correction"):
            raise ValueError(f"{path}: does not hold corrections")
        axes = [np.asarray(doc["axes"][k], dtype=float) for k in "xyz"]
        values = np.asarray(doc["correction"], dtype=float)
        t = tuple(float(v) for v in doc.get("tool_offset", (0, 0, 0)))
    else:
        meta, rows, header = {}, [], None
        for number, row in enumerate(csv.reader(text.splitlines()), start=1):
            if not row or not "".join(row).strip():
                continue
            if header is None and row[0].lstrip().startswith("#"):
                key, _, value = ",".join(row).lstrip("# ").partition(":")
                meta[key.strip()] = value.strip()
                continue
            if header is None:
                header = [h.strip() for h in row]
                missing = [c for c in ("x", "y", "z", "dx", "dy", "dz") if c not in header]
                if missing:
                    raise ValueError(f"{path}, line {number}: the header has no column "
                                     f"{', '.join(missing)} (a grid.csv has x, y, z, dx, dy, "
                                     "dz)")
                cols = [header.index(c) for c in ("x", "y", "z", "dx", "dy", "dz")]
                continue
            try:
                rows.append([float(row[c]) for c in cols])
            except (IndexError, ValueError):
                raise ValueError(f"{path}, line {number}: not six numbers") from None
        if not meta.get("format", "").startswith("volmap-grid") or meta.get("units") != "mm":
            raise ValueError(f"{path}: not a volmap-grid file in mm")
        if not meta.get("sign", "").startswith("correction"):
            raise ValueError(f"{path}: does not hold corrections")
        data = np.array(rows, dtype=float).reshape(-1, 6)
        axes = [np.unique(data[:, j]) for j in range(3)]
        shape = tuple(a.size for a in axes)
        if math.prod(shape) != len(data):
            raise ValueError(f"{path}: the rows do not form a complete grid")
        flat = np.ravel_multi_index([np.searchsorted(a, data[:, j]) for j, a in enumerate(axes)],
                                    shape)
        if np.unique(flat).size != flat.size:
            raise ValueError(f"{path}: a node appears twice")
        values = np.empty((*shape, 3))
        values.reshape(-1, 3)[flat] = data[:, 3:]
        t = tuple(float(v) for v in meta.get("tool_offset", "0,0,0").split(","))
    shape = (*(a.size for a in axes), 3)
    if values.shape != shape or not np.all(np.isfinite(values)):
        raise ValueError(f"{path}: correction array of shape {values.shape}, expected {shape}")
    for a in axes:
        if a.size < 1 or np.any(np.diff(a) <= 0) or not np.all(np.isfinite(a)):
            raise ValueError(f"{path}: grid axes must be finite and strictly increasing")
    return GridCompensation(*axes, values, t, str(path))  # type: ignore[arg-type]


# ====================================================================== LinuxCNC
# drivers/linuxcnc_files.py (LinuxCNC's own rules): imported above.


# ====================================================================== loading


def load_compensation(path: str | Path) -> Compensation:
    """A grid (``.csv``/``.json``) or a LinuxCNC set (``.ini`` or a directory with
    ``ini-snippet.ini``; a directory with only ``grid.json``/``grid.csv`` loads the grid).

    Raises
    ------
    ValueError
        The file is neither, or is malformed (the message names it).
    OSError
        It cannot be read.
    """
    path = Path(path)
    try:
        return _load(path)
    except UnicodeDecodeError as exc:  # a ValueError whose words name neither file nor byte
        raise ValueError(f"{path}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at "
                         f"offset {exc.start}): not a volmap grid or LinuxCNC set") from None
    except ValueError as exc:
        if str(path) in str(exc):
            raise
        raise ValueError(f"{path}: not a volmap grid or LinuxCNC set ({exc})") from None
    except (KeyError, TypeError, AttributeError, IndexError) as exc:
        # a JSON document of another shape (a list, a missing key, a string for a number)
        what = f"no {exc}" if isinstance(exc, KeyError) else str(exc)
        raise ValueError(f"{path}: not a volmap grid or LinuxCNC set ({what})") from None


def _load(path: Path) -> Compensation:
    if path.is_dir():
        if (path / "ini-snippet.ini").is_file():
            return read_linuxcnc(path)
        for name in ("grid.json", "grid.csv"):
            if (path / name).is_file():
                return read_grid_file(path / name)
        raise ValueError(f"{path}: no ini-snippet.ini, grid.json or grid.csv in this directory")
    if not path.exists():
        raise FileNotFoundError(2, "no such file", str(path))
    suffix = path.suffix.lower()
    if suffix == ".ini":
        return read_linuxcnc(path)
    if suffix in (".csv", ".json"):
        return read_grid_file(path)
    raise ValueError(f"{path}: expected a grid (.csv, .json) or a LinuxCNC INI (.ini)")


def apply(compensation: Compensation | None, commanded: Sequence[float] | np.ndarray,
          direction: np.ndarray | None = None) -> np.ndarray:
    """Axis positions the compensated controller drives to: commanded + correction, (n, 3)."""
    p = np.atleast_2d(np.asarray(commanded, dtype=float))
    if compensation is None:
        return p.copy()
    return p + compensation.correction(p, direction)
