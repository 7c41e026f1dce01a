"""``volmap locate``: real-time trilateration of samples with the stations of a solved network.

Registered in :mod:`app.cli.group` with ``cli.add_command(locate_command)``; :func:`app.cli.main`
runs it with the error handling of every ``volmap`` command (one line, exit 2).
"""

from __future__ import annotations

from pathlib import Path

import click

from app.cli.options import DECIMAL, in_range, sigma_in_range
from app.errors import InputError, VolmapError
from app.paths import guard_outputs


class LocateCliError(VolmapError):
    """A bad flag or combination of flags."""


class NothingLocated(VolmapError):
    """No sample could be solved (the outputs are written: the failed list says why)."""

    exit_code = 1


@click.command("locate")
@click.argument("samples", type=click.Path(path_type=Path))
@click.option("--stations", "stations_path", type=click.Path(path_type=Path), required=True,
              help="Fixed stations: stations.csv as 'volmap solve' writes it (station, segment, "
              "X, Y, Z, dead_path; optional rx, ry, rz orientation, rad).")
@click.option("--sync-window", type=DECIMAL, default=0.002, show_default=True,
              callback=in_range(0.0),
              help="Readings within this many seconds of a sample's first reading form one "
              "sample.")
@click.option("--distance", type=click.Choice(["relative", "absolute"]), default=None,
              help="Interferometer readings (range = distance + dead path) or absolute ranges; "
              "default: the file's '# distance:' metadata, else relative.")
@click.option("--sigma-offset", type=DECIMAL, default=1e-4, show_default=True,
              callback=sigma_in_range("offset"), help="Range 1-sigma offset, mm.")
@click.option("--sigma-ppm", type=DECIMAL, default=0.15, show_default=True,
              callback=sigma_in_range("ppm"), help="Range 1-sigma proportional part, ppm.")
@click.option("--sigma-angle", type=DECIMAL, default=1.0, show_default=True,
              callback=sigma_in_range("angle", zero=False),
              help="Angle (hz, vt) 1-sigma, arc seconds.")
@click.option("--out", "out_path", type=click.Path(path_type=Path), default=None,
              help="Positions CSV (default: SAMPLES' folder / <name>.positions.csv).")
@click.option("--failed", "failed_path", type=click.Path(path_type=Path), default=None,
              help="Samples that could not be solved (default: beside --out, "
              "<out name>.failed.csv).")
@click.option("--force", is_flag=True, help="Replace existing --out and --failed files "
              "(never SAMPLES or --stations).")
def locate_command(samples: Path, stations_path: Path, sync_window: float, distance: str | None,
                   sigma_offset: float, sigma_ppm: float, sigma_angle: float,
                   out_path: Path | None, failed_path: Path | None, force: bool) -> None:
    """Locate the reflector in every sample of SAMPLES (time, station, distance[, hz, vt])."""
    from app.locate import LocateError, LocateOptions, locate
    from app.locate_io import (
        default_failed_path,
        failure_counts,
        read_samples,
        read_stations,
        write_positions,
    )

    if sigma_offset == 0 and sigma_ppm == 0:
        raise LocateCliError("--sigma-offset and --sigma-ppm are both 0: ranges need a sigma")
    out = out_path or samples.parent / f"{samples.stem}.positions.csv"
    # an --out without a name ('' is '.', or '/') is a folder: guard_outputs refuses it
    # naming --out (default_failed_path has no name to build on)
    failed = failed_path or (default_failed_path(out) if out.name else out)
    guard_outputs([("--out", out), ("--failed", failed)],
                  [("SAMPLES", samples), ("--stations", stations_path)], force=force)
    stations, source = read_stations(stations_path)
    table = read_samples(samples, stations, source, distance)
    options = LocateOptions(sync_window=sync_window, sigma_offset=sigma_offset,
                            sigma_ppm=sigma_ppm, sigma_angle=sigma_angle)
    try:
        result = locate(stations, table.time, table.station, table.range, table.hz, table.vt,
                        options)
    except LocateError as exc:
        line = None if exc.reading is None else int(table.line[exc.reading])
        raise InputError(str(exc), path=str(samples), line=line, column=exc.column) from None
    try:
        write_positions(result, table, stations, out, failed, options.max_iter)
    except OSError as exc:
        raise LocateCliError(f"cannot write {out} / {failed}: {exc.strerror or exc}") from None
    n = len(result)
    solved = int(result.ok.sum())
    ambiguous = int(result.ambiguous.sum())
    click.echo(f"volmap locate: {n} samples from {len(table.time)} readings: {solved} located"
               f" ({ambiguous} ambiguous), {n - solved} failed")
    click.echo(f"positions: {out}")
    reasons = "; ".join(f"{c} {r}" for r, c in failure_counts(result, options.max_iter).items())
    click.echo(f"failed:    {failed}" + (f" ({reasons})" if reasons else ""))
    if solved == 0 and n:
        raise NothingLocated(f"no sample could be located: {n} failed, listed in {failed}")
