"""LinuxCNC's compensation files read by LinuxCNC's own rules (issue 9; docs/export-linuxcnc.md).

The COMP_FILE tables as ``usrmotLoadComp`` and the motion module take them (``fgets`` of at most
LINELEN − 1 characters, ``sscanf("%lf %lf %lf")``, at most EMCMOT_COMP_SIZE increasing entries,
``compute_screw_comp``'s interpolation in C ``float``), the INI keys as ``IniFile::Find`` finds
them, and the ``setp matrixkins.C_..`` lines of a HAL file. This is the consumer's parser written
from its source, not the project's writer read back: the simulated controller
(drivers/sim/compensation.py) applies what it reads, ``volmap export --baseline`` reads an
installed set with it (app/export_baseline.py), and the tests hold the LinuxCNC writer to it.
"""

from __future__ import annotations

import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

#: ``EMCMOT_COMP_SIZE``: entries the motion module accepts per joint.
EMCMOT_COMP_SIZE = 256
#: ``LINELEN`` (src/emc/…/config.h): ``fgets(buffer, LINELEN, fp)`` reads at most LINELEN − 1.
LINELEN = 255

_NUMBER = re.compile(
    r"[ \t\n\v\f\r]*([+-]?(?:0[xX](?:[0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)(?:[pP][+-]?\d+)?"
    r"|(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"
    r"|[iI][nN][fF](?:[iI][nN][iI][tT][yY])?"
    r"|[nN][aA][nN](?:\([0-9A-Za-z_]*\))?))"
)


def sscanf_doubles(line: str, count: int) -> list[float]:
    """What C ``sscanf(line, "%lf %lf …")`` (``count`` conversions) assigns: the numbers parsed
    before the first failure (strtod syntax: decimal, hex, inf, nan; leading white space skipped;
    a space in the format matches any white space, also none)."""
    out: list[float] = []
    pos = 0
    for _ in range(count):
        m = _NUMBER.match(line, pos)
        if m is None:
            break
        text = m.group(1)
        if text.lstrip("+-")[:2].lower() == "0x":
            sign = -1.0 if text.startswith("-") else 1.0
            value = sign * float.fromhex(text.lstrip("+-"))
        else:
            value = float(text)
        out.append(value)
        pos = m.end()
    return out


def fgets_lines(text: str) -> list[str]:
    """The successive buffers ``fgets(buffer, LINELEN, fp)`` returns: lines, with lines longer
    than LINELEN − 1 characters split into pieces."""
    out = []
    for line in text.splitlines(keepends=True):
        while len(line) > LINELEN - 1:
            out.append(line[: LINELEN - 1])
            line = line[LINELEN - 1 :]
        if line:
            out.append(line)
    return out


@dataclass
class CompTable:
    """One joint's compensation table as the motion module holds it.

    Attributes
    ----------
    nominal : (n,) float
    forward, reverse : (n,) float
        Trims (type-1 meaning: added to the commanded joint position), mm.
    errors : list of str
        What the motion module would have reported (entries it refused).
    lines_read : int
        Lines consumed before reading stopped.
    """

    nominal: np.ndarray
    forward: np.ndarray
    reverse: np.ndarray
    errors: list[str] = field(default_factory=list)
    lines_read: int = 0

    def trim(self, q: np.ndarray, direction: np.ndarray | float | None = None) -> np.ndarray:
        """The trim at joint positions ``q`` (``compute_screw_comp``): linear between entries,
        the end values outside; forward for direction ≥ 0 or None, reverse for < 0. Trims and
        slopes are stored as C ``float`` like ``emcmot_comp_entry_t``."""
        q = np.asarray(q, dtype=float)
        if self.nominal.size == 0:
            return np.zeros_like(q)
        d = np.ones_like(q) if direction is None else np.broadcast_to(
            np.asarray(direction, dtype=float), q.shape)
        out = np.empty_like(q)
        for table, mask in ((self.forward, d >= 0), (self.reverse, d < 0)):
            if not mask.any():
                continue
            trim32 = table.astype(np.float32)
            slope = np.zeros(table.size, dtype=np.float32)
            if table.size > 1:
                slope[:-1] = ((trim32[1:].astype(float) - trim32[:-1].astype(float))
                              / np.diff(self.nominal)).astype(np.float32)
            qm = q[mask]
            i = np.searchsorted(self.nominal, qm, side="right") - 1
            below = i < 0
            i = np.clip(i, 0, table.size - 1)
            value = trim32[i].astype(float) + slope[i].astype(float) * (qm - self.nominal[i])
            value[below] = float(trim32[0])
            out[mask] = value
        return out


def read_comp_file(path: str | Path, comp_type: int = 1) -> CompTable:
    """Read a LinuxCNC COMP_FILE exactly as LinuxCNC does.

    ``usrmotLoadComp``: ``fgets`` each line, ``sscanf("%lf %lf %lf")``, stop at the first line
    that does not give three numbers; type 0 converts (nominal, forward, reverse) positions to
    trims nominal − position, type 1 takes the trims as they are. Then ``EMCMOT_SET_JOINT_COMP``
    per entry: refused (error, reading goes on) beyond 256 entries or when the nominal does not
    increase.
    """
    text = Path(path).read_text(encoding="latin-1")
    nominal, fwd, rev, errors = [], [], [], []
    read = 0
    for buffer in fgets_lines(text):
        values = sscanf_doubles(buffer, 3)
        if len(values) != 3:
            break
        read += 1
        nom, f, r = values
        if comp_type == 0:
            f, r = nom - f, nom - r
        if len(nominal) >= EMCMOT_COMP_SIZE:
            errors.append(f"too many compensation entries (line {read})")
            continue
        previous = nominal[-1] if nominal else -sys.float_info.max  # array[0] is -DBL_MAX
        if nom <= previous:  # a NaN passes this test in LinuxCNC too
            errors.append(f"compensation values must increase (line {read})")
            continue
        nominal.append(nom)
        fwd.append(f)
        rev.append(r)
    return CompTable(np.array(nominal), np.array(fwd), np.array(rev), errors, read)


def read_ini(path: str | Path) -> dict[str, dict[str, str]]:
    """Sections and keys of a LinuxCNC INI file (``#``/``;`` comment lines; the first value of
    a repeated key, as ``IniFile::Find``)."""
    sections: dict[str, dict[str, str]] = {}
    current: dict[str, str] | None = None
    for raw in Path(path).read_text(encoding="utf-8").splitlines():
        line = raw.strip()
        if not line or line[0] in "#;":
            continue
        if line.startswith("[") and "]" in line:
            current = sections.setdefault(line[1 : line.index("]")].strip(), {})
            continue
        key, sep, value = line.partition("=")
        if sep and current is not None:
            current.setdefault(key.strip(), value.strip())
    return sections


#: Kinematics modules with the matrix parameters ``<name>.C_xx`` … ``C_zz``: joint = C·p.
MATRIX_KINEMATICS = ("matrixkins", "volmapkins")


def read_matrixkins(path: str | Path, component: str = "matrixkins") -> np.ndarray:
    """The matrix C set by ``setp matrixkins.C_ij value`` lines of a HAL file (identity where
    not set); ``component="volmapkins"`` for volmap's kinematics module."""
    c = np.eye(3)
    index = {"x": 0, "y": 1, "z": 2}
    prefix = f"{component}.C_"
    for raw in Path(path).read_text(encoding="utf-8").splitlines():
        words = raw.split("#", 1)[0].split()
        if len(words) == 3 and words[0] == "setp" and words[1].startswith(prefix):
            ij = words[1][len(prefix):]
            if len(ij) != 2 or any(ch not in index for ch in ij):
                raise ValueError(f"{path}: unknown parameter {words[1]}")
            c[index[ij[0]], index[ij[1]]] = float(words[2])
    return c


@dataclass(frozen=True)
class LinuxCNCCompensation:
    """Joint tables + matrixkins: axes driven to C·p + trim(C·p)."""

    tables: tuple[CompTable | None, CompTable | None, CompTable | None]
    matrix: np.ndarray = field(default_factory=lambda: np.eye(3))
    source: str = ""
    kind: str = "linuxcnc"

    def correction(self, commanded: np.ndarray, direction: np.ndarray | None = None
                   ) -> np.ndarray:
        p = np.atleast_2d(np.asarray(commanded, dtype=float))
        joints = p @ self.matrix.T
        motor = joints.copy()
        for j, table in enumerate(self.tables):
            if table is not None:
                d = None if direction is None else float(np.asarray(direction)[j])
                motor[:, j] += table.trim(joints[:, j], d)
        return motor - p


def read_linuxcnc(path: str | Path) -> LinuxCNCCompensation:
    """Load a LinuxCNC set from its INI (snippet) file or the directory holding
    ``ini-snippet.ini``: ``[JOINT_0..2]COMP_FILE``/``COMP_FILE_TYPE`` (joints 0, 1, 2 = X, Y, Z
    as matrixkins and trivkins coordinates=XYZ have them) and, with
    ``[KINS]KINEMATICS = matrixkins`` (or volmapkins), the ``setp matrixkins.C_..`` lines of its
    ``[HAL]HALFILE``.
    """
    path = Path(path)
    ini = path / "ini-snippet.ini" if path.is_dir() else path
    sections = read_ini(ini)
    tables: list[CompTable | None] = [None, None, None]
    for j in range(3):
        joint = sections.get(f"JOINT_{j}", {})
        if "COMP_FILE" in joint:
            kind = int(joint.get("COMP_FILE_TYPE", "0"))
            tables[j] = read_comp_file(ini.parent / joint["COMP_FILE"], kind)
    matrix = np.eye(3)
    kins = sections.get("KINS", {}).get("KINEMATICS", "").split()[:1]
    if kins and kins[0] in MATRIX_KINEMATICS:
        hal = sections.get("HAL", {}).get("HALFILE")
        if hal is None:
            raise ValueError(f"{ini}: KINEMATICS = {kins[0]} but no [HAL]HALFILE with its "
                             "parameters")
        matrix = read_matrixkins(ini.parent / hal, kins[0])
    if all(t is None for t in tables) and np.array_equal(matrix, np.eye(3)):
        raise ValueError(f"{ini}: no [JOINT_0..2] COMP_FILE and no matrixkins matrix")
    return LinuxCNCCompensation((tables[0], tables[1], tables[2]), matrix, str(ini))
