"""Per-station instrument uncertainty file (TOML) for networks of mixed trackers.

```toml
# all lengths mm, angles arc seconds; [default] applies to stations not listed
[default]
sigma_offset = 0.0001
sigma_ppm = 0.15
sigma_angle = 1.0

[station.T3]          # e.g. an older tracker
sigma_offset = 0.005
sigma_ppm = 1.0
sigma_angle = 2.0
use_angles = false    # weigh this station's angles out
```
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

from app.adjustment.solve import Instrument
from app.errors import InputError
from app.paths import check_input
from app.sigma_limits import SIGMA_LIMITS

KEYS = {"sigma_offset", "sigma_ppm", "sigma_angle", "use_angles"}


def read_instruments(path: Path, stations: list[str], default: Instrument
                     ) -> dict[str, Instrument]:
    """The instrument model of every station named in ``path`` (others keep ``default``).

    Raises
    ------
    InputError
        A missing or unparsable file, an unknown key or station, a negative or non-finite sigma.
    """
    if Path(path).exists():
        check_input(Path(path))  # a folder, FIFO or device: refused, never waited on
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError("instrument file not found", path=str(path)) from None
    except UnicodeDecodeError as exc:
        raw = Path(path).read_bytes()
        raise InputError(f"not UTF-8 text (byte 0x{raw[exc.start]:02x}): not a TOML instrument "
                         "file", path=str(path), line=raw.count(b"\n", 0, exc.start) + 1) from None
    except OSError as exc:
        raise InputError(f"cannot read instrument file ({exc.strerror or exc})",
                         path=str(path)) from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"not valid TOML: {exc}", path=str(path)) from None
    unknown = set(data) - {"default", "station"}
    if unknown:
        raise InputError(f"unknown table [{sorted(unknown)[0]}] (expected [default] and "
                         "[station.ID])", path=str(path))
    base = _instrument(data.get("default", {}), default, path, "default")
    result = {}
    for station, table in data.get("station", {}).items():
        if station not in stations:
            raise InputError(f"[station.{station}]: no such station in the measurements "
                             f"(stations: {', '.join(stations)})", path=str(path))
        result[station] = _instrument(table, base, path, f"station.{station}")
    for station in stations:
        result.setdefault(station, base)
    return result


def _instrument(table: dict, base: Instrument, path: Path, where: str) -> Instrument:
    if not isinstance(table, dict):
        raise InputError(f"[{where}] must be a table", path=str(path))
    bad = set(table) - KEYS
    if bad:
        raise InputError(f"[{where}]: unknown key '{sorted(bad)[0]}' (expected one of "
                         f"{', '.join(sorted(KEYS))})", path=str(path))
    values = {}
    for key in ("sigma_offset", "sigma_ppm", "sigma_angle"):
        if key in table:
            v = table[key]
            lo, hi, unit = SIGMA_LIMITS[key.removeprefix("sigma_")]
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) \
                    or not (v == 0 or lo <= v < hi):
                raise InputError(f"[{where}] {key} = {v!r}: must be a number, 0 or >= {lo:g} "
                                 f"and < {hi:g} {unit}", path=str(path))
            values[key] = float(v)
    if "use_angles" in table and not isinstance(table["use_angles"], bool):
        raise InputError(f"[{where}] use_angles must be true or false", path=str(path))
    inst = Instrument(
        sigma_offset=values.get("sigma_offset", base.sigma_offset),
        sigma_ppm=values.get("sigma_ppm", base.sigma_ppm),
        sigma_angle=values.get("sigma_angle", base.sigma_angle),
        use_angles=table.get("use_angles", base.use_angles),
    )
    if inst.sigma_offset == 0 and inst.sigma_ppm == 0:
        raise InputError(f"[{where}]: sigma_offset and sigma_ppm are both 0", path=str(path))
    if inst.sigma_angle == 0:
        raise InputError(f"[{where}]: sigma_angle is 0", path=str(path))
    return inst
