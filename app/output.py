"""Write an adjustment's results (points, stations, residuals, summary) atomically."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np

from app.adjustment import AdjustmentResult
from app.adjustment.model import ARCSEC
from app.adjustment.network import DISTANCE, KIND_NAMES
from app.csvout import Column, write_csv
from app.durable import fsync_dir

MM = "%.9f"  # mm to the picometre: far below any uncertainty, exact enough to re-read


POINTS_COMMENTS = (
    "units: x, y, z, dx, dy, dz, ux, uy, uz, u in mm",
    "deviation: dx, dy, dz = adjusted - nominal (x, y, z adjusted, in the datum of "
    "summary.json; not a correction)",
    "u: standard uncertainty (1 sigma, k = 1); u = sqrt(ux^2 + uy^2 + uz^2)",
    "digits: 1 pm, so that a re-read reproduces the adjustment (u is 0.1-1 um)",
)


STATIONS_COMMENTS = (
    "units: X, Y, Z, dead_path, uX, uY, uZ, u_dead_path in mm; rx, ry, rz, urx, ury, urz in rad",
    "orientation: rx, ry, rz = rotation vector, tracker frame -> network frame (empty for a "
    "station without angles); one row per dead-path segment",
    "u: standard uncertainty (1 sigma, k = 1) of the position, dead path and orientation",
    "digits: 1 pm, so that a re-read reproduces the adjustment",
)

RESIDUALS_COMMENTS = (
    "units: residual in the row's unit (mm for a distance, arcsec for hz and vt); "
    "normalized_residual and redundancy have none",
    "residual: v = computed - observed (adjusted geometry minus the reading)",
    "normalized_residual: Baarda's w = v / sigma_v (sigma_v: the a-priori 1 sigma, k = 1, of v); "
    "flagged: |w| > 3.29 (or |w| / sigma0 > 3.29 when the chi2 test rejects the sigma)",
    "rejected: removed by --reject (the rows after the used ones; redundancy empty)",
)

COMMENTS = {"points.csv": POINTS_COMMENTS, "stations.csv": STATIONS_COMMENTS,
            "residuals.csv": RESIDUALS_COMMENTS}
"""The ``# key: value`` lines each result table starts with (units, meaning, k)."""


def points_columns(result: AdjustmentResult) -> list[Column]:
    """point, adjusted x y z, corrections dx dy dz (adjusted - nominal), 1-sigma ux uy uz u; mm."""
    p, d, u = result.state.points, result.correction, result.point_uncertainty
    return [("point", result.network.point_ids, "%s"),
            *[(name, p[:, i], MM) for i, name in enumerate("xyz")],
            *[(name, d[:, i], MM) for i, name in enumerate(("dx", "dy", "dz"))],
            *[(name, u[:, i], MM) for i, name in enumerate(("ux", "uy", "uz", "u"))]]


def covariance_columns(result: AdjustmentResult) -> list[Column]:
    """The 3x3 covariance of every adjusted point (upper triangle), mm^2."""
    c = result.cov_points
    pairs = {"sxx": (0, 0), "sxy": (0, 1), "sxz": (0, 2), "syy": (1, 1), "syz": (1, 2),
             "szz": (2, 2)}
    return [("point", result.network.point_ids, "%s"),
            *[(name, c[:, i, j], "%.6e") for name, (i, j) in pairs.items()]]


def stations_columns(result: AdjustmentResult) -> list[Column]:
    """One row per segment: station position, dead path and their 1-sigma; mm."""
    net, state = result.network, result.state
    u_pos, u_dead = result.station_uncertainty
    k = net.segment_station
    return [("station", [net.station_ids[i] for i in k], "%s"),
            ("segment", net.segment_ids, "%s"),
            *[(name, state.stations[k, i], MM) for i, name in enumerate("XYZ")],
            ("dead_path", state.dead_path if net.relative else np.full(net.n_segments, np.nan),
             MM),
            *[(name, u_pos[k, i], MM) for i, name in enumerate(("uX", "uY", "uZ"))],
            ("u_dead_path", u_dead, MM),
            *orientation_columns(result, k)]


def orientation_columns(result: AdjustmentResult, k: np.ndarray) -> list[Column]:
    """Orientation (tracker frame -> network frame) as a rotation vector, rad, and its 1-sigma;
    empty for stations that observe no angles."""
    from scipy.spatial.transform import Rotation
    rotvec = Rotation.from_matrix(result.state.orientation).as_rotvec()
    rotvec[~result.network.station_angles] = np.nan
    u = result.orientation_uncertainty
    return [*[(name, rotvec[k, i], "%.12f") for i, name in enumerate(("rx", "ry", "rz"))],
            *[(name, u[k, i], "%.3e") for i, name in enumerate(("urx", "ury", "urz"))]]


def residuals_columns(result: AdjustmentResult) -> list[Column]:
    """One row per observation used, then one per rejected observation (mm; w and r unitless)."""
    net, rej = result.network, result.rejected

    def ids(names: list[str], index: np.ndarray, key: str) -> list[str]:
        return [names[i] for i in index.tolist()] + [r[key] for r in rej]

    used = np.zeros(net.n_observations, dtype=bool)
    angle = net.obs_kind != DISTANCE
    residual = np.where(angle, result.residual / ARCSEC, result.residual)
    kinds = np.asarray(KIND_NAMES, dtype=object)[net.obs_kind].tolist()
    units = np.where(angle, "arcsec", "mm").tolist()
    return [
        ("station", ids(net.station_ids, net.obs_station, "station"), "%s"),
        ("segment", ids(net.segment_ids, net.obs_segment, "segment"), "%s"),
        ("point", ids(net.point_ids, net.obs_point, "point"), "%s"),
        ("line", np.append(net.obs_rows, [r["line"] for r in rej]).astype(int), "%d"),
        ("residual", np.append(residual, [r["residual"] for r in rej]), MM),
        ("normalized_residual", np.append(result.normalized_residual,
                                          [r["normalized_residual"] for r in rej]), "%.6f"),
        ("redundancy", np.append(result.redundancy, np.full(len(rej), np.nan)), "%.6f"),
        ("flagged", np.append(result.flagged, np.ones(len(rej), dtype=bool)), "%s"),
        ("rejected", np.append(used, np.ones(len(rej), dtype=bool)), "%s"),
        ("kind", kinds + [r["kind"] for r in rej], "%s"),
        ("unit", units + [r["unit"] for r in rej], "%s"),
    ]


def json_safe(value):
    """Replace NaN and infinities (not JSON) by None, recursively."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, float | np.floating) and not np.isfinite(value):
        return None
    if isinstance(value, np.generic):
        return value.item()
    return value


def monte_carlo_columns(result: AdjustmentResult, mc) -> list[Column]:
    """Empirical 1-sigma of every point from --monte-carlo and its ratio to the reported u."""
    return [("point", result.network.point_ids, "%s"),
            *[(name, mc.u[:, i], MM) for i, name in enumerate(("ux", "uy", "uz", "u"))],
            ("ratio", mc.ratio[:, 3], "%.4f")]


def write_results(result: AdjustmentResult, out_dir: Path, summary: dict,
                  monte_carlo=None) -> list[Path]:
    """Write points.csv, point_covariance.csv, stations.csv, residuals.csv, summary.json.

    Every file is written (and fsynced) to a temporary file in ``out_dir`` first and renamed into
    place only when all of them are complete, summary.json last, and the folder is fsynced after
    the renames; on failure the temporary files
    (and ``out_dir``, if this call created it) are removed and earlier results stay as they were.
    """
    out_dir = Path(out_dir)
    created = not out_dir.exists()
    out_dir.mkdir(parents=True, exist_ok=True)
    tables = {
        "points.csv": points_columns(result),
        "point_covariance.csv": covariance_columns(result),
        "stations.csv": stations_columns(result),
        "residuals.csv": residuals_columns(result),
    }
    if monte_carlo is not None:
        tables["monte_carlo.csv"] = monte_carlo_columns(result, monte_carlo)
    staged: list[tuple[str, Path]] = []
    try:
        for name, columns in tables.items():
            notes = COMMENTS.get(name, ())
            staged.append((name, stage_file(out_dir, lambda f, c=columns, n=notes:
                                            write_csv(f, c, n))))
        text = json.dumps(json_safe(summary), indent=2, allow_nan=False) + "\n"
        staged.append(("summary.json", stage_file(out_dir, lambda f: f.write(text))))
    except BaseException:
        for _, tmp in staged:
            _discard(tmp)
        if created and not any(out_dir.iterdir()):
            out_dir.rmdir()
        raise
    written = []
    for name, tmp in staged:
        os.replace(tmp, out_dir / name)
        written.append(out_dir / name)
    fsync_dir(out_dir)  # the renames themselves survive a power loss
    return written


def stage_file(out_dir: Path, write) -> Path:
    """Write a temporary file in ``out_dir`` with ``write(f)``, fsynced; the caller renames it."""
    fd, tmp = tempfile.mkstemp(dir=out_dir, prefix=".volmap-", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
    except BaseException:
        _discard(Path(tmp))
        raise
    return Path(tmp)


def _discard(tmp: Path) -> None:
    """Remove a temporary file; never raise (the caller reports the first error)."""
    try:
        tmp.unlink(missing_ok=True)
    except OSError:
        pass
