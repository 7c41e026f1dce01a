"""``volmap solve``: the network adjustment of a measurement table or a session."""

from __future__ import annotations

import json
from pathlib import Path

import click
from rich.console import Console
from rich.table import Table
from rich.text import Text

from app import __version__
from app.cli.options import (
    DECIMAL,
    in_range,
    integer,
    refuse_stored,
    refuse_untestable,
    sigma_in_range,
)
from app.errors import InputError, VolmapError
from app.exclude import exclude_option, session_excluding, table_excluding
from app.paths import check_input, guard_folder, refuse_earlier_results, remove_stale

MAX_MONTE_CARLO = 100_000
"""Largest --monte-carlo: each copy is a full re-solve (10⁵ copies of a 36-point network take
minutes; the 1σ of an empirical u from N copies is u/√(2N), 0.2 % at 10⁵)."""

RESULT_FILES = ("points.csv", "point_covariance.csv", "stations.csv", "residuals.csv",
                "monte_carlo.csv", "summary.json")
"""What ``volmap solve`` writes into its --out folder."""


class CliError(VolmapError):
    """A bad flag or a bad combination of flags."""


@click.command("solve")
@click.argument("input", type=click.Path(path_type=Path))
@click.option("--distance", type=click.Choice(["relative", "absolute"]), default=None,
              help="Interferometer (dead path unknown) or absolute distances; default: the "
              "file's '# distance:' metadata, else relative.")
@click.option("--solver", type=click.Choice(["sparse", "svd"]), default="sparse",
              show_default=True, help="Schur-complement sparse solver or dense truncated SVD.")
@click.option("--svd-threshold", "svd_threshold", type=DECIMAL, default=None,
              callback=in_range(0.0, 1.0, open_lo=True),
              help="K in eps = K*max(s) (seed 000 eq. 18); for --solver svd  [default: 0.001]")
@click.option("--sigma-offset", type=DECIMAL, default=1e-4, show_default=True,
              callback=sigma_in_range("offset"), help="Distance 1-sigma offset, mm.")
@click.option("--sigma-ppm", type=DECIMAL, default=0.15, show_default=True,
              callback=sigma_in_range("ppm"), help="Distance 1-sigma proportional part, ppm.")
@click.option("--sigma-angle", type=DECIMAL, default=1.0, show_default=True,
              callback=sigma_in_range("angle", zero=False),
              help="Angle (hz, vt) 1-sigma, arc seconds.")
@click.option("--angle-weight", type=DECIMAL, default=1.0, show_default=True,
              callback=sigma_in_range("weight"),
              help="Relative weight of angles: divides their sigma; 0 weighs them out.")
@click.option("--range-weight", type=DECIMAL, default=1.0, show_default=True,
              callback=sigma_in_range("weight", zero=False),
              help="Relative weight of distances: divides their sigma.")
@click.option("--instruments", type=click.Path(path_type=Path), default=None,
              help="Per-station instrument file (TOML) for networks of mixed trackers.")
@click.option("--monte-carlo", "monte_carlo_runs",
              type=integer(min=0, max=MAX_MONTE_CARLO), default=0,
              help="Check the reported uncertainty by re-solving N perturbed copies "
              f"(at most {MAX_MONTE_CARLO}).")
@click.option("--seed", type=integer(min=0), default=0, show_default=True,
              help="Seed for --monte-carlo (a non-negative integer).")
@click.option("--air", type=click.Choice(["tracker", "edlen"]), default="tracker",
              show_default=True,
              help="tracker: the distances are compensated for air already; edlen: they are "
              "not, apply the modified Edlén equation per reading from the temperature, "
              "pressure and humidity columns (reading and dead path alike).")
@click.option("--wavelength", type=DECIMAL, default=633.0, show_default=True,
              callback=in_range(200.0, 2000.0), help="Vacuum wavelength for --air edlen, nm.")
@click.option("--reject", is_flag=True, help="Remove flagged blunders one at a time and re-solve.")
@click.option("--out", "out_dir", type=click.Path(path_type=Path), default=None,
              help="Output directory (default: INPUT's folder / <name>.solve).")
@click.option("--json", "as_json", is_flag=True, help="Print summary.json to standard output.")
@click.option("--force", is_flag=True,
              help="Replace earlier results: the result files in --out and the adjustment a "
              "session INPUT already holds (/results/solve).")
@exclude_option
def solve_command(input: Path, distance: str | None, solver: str, svd_threshold: float,
                  sigma_offset: float, sigma_ppm: float, sigma_angle: float, angle_weight: float,
                  range_weight: float, instruments: Path | None, monte_carlo_runs: int,
                  seed: int, air: str, wavelength: float, reject: bool, out_dir: Path | None,
                  as_json: bool, exclude: tuple[str, ...] = (), force: bool = False) -> None:
    """Adjust the multilateration network in the measurement table INPUT.

    Distances are always used; a table with hz and vt columns adds the angle observations
    (their stations get orientation unknowns).
    """
    from app.adjustment import Instrument, NetworkError, SolveOptions, adjust
    from app.adjustment.montecarlo import monte_carlo
    from app.adjustment.prune import leave_out_thin_points
    from app.instruments import read_instruments
    from app.measurements import read_measurements
    from app.network_refusal import network_input_error
    from app.output import json_safe, write_results

    if svd_threshold is not None and solver != "svd":
        raise CliError("--svd-threshold applies to --solver svd only")
    svd_threshold = 1e-3 if svd_threshold is None else svd_threshold
    if sigma_offset == 0 and sigma_ppm == 0:
        raise CliError("--sigma-offset and --sigma-ppm are both 0: observations need a sigma")
    session = _is_session(input)
    out_dir = out_dir or input.parent / f"{input.stem}.solve"
    guard_folder("--out", out_dir, RESULT_FILES, [("INPUT", input),
                                                  ("--instruments", instruments)])
    if session:
        from app.lock import session_lock
        from app.session import read_session

        # one writer per session: held until the results are stored in it
        click.get_current_context().with_resource(session_lock(input))

        stored = read_session(input)
        table, excluded = session_excluding(stored, exclude)
        defaults = _plan_sigmas(stored.plan_text)
        ctx = click.get_current_context()
        if ctx.get_parameter_source("sigma_offset") is click.core.ParameterSource.DEFAULT:
            sigma_offset = defaults.get("sigma_offset_mm", sigma_offset)
        if ctx.get_parameter_source("sigma_ppm") is click.core.ParameterSource.DEFAULT:
            sigma_ppm = defaults.get("sigma_ppm", sigma_ppm)
        if distance is None and "distance" in defaults:
            distance = defaults["distance"]
    else:
        table, excluded = table_excluding(read_measurements(input), exclude)
    mode = distance or table.distance_mode or "relative"
    net = table.to_network(relative=mode == "relative")
    if air == "edlen":
        net = _with_refraction(table, net, wavelength, str(input))
    # points seen from too few stations (a stop skipped) are left out, with a note each
    net, thin = leave_out_thin_points(net)
    per_station = None
    if instruments is not None:
        per_station = read_instruments(instruments, net.station_ids,
                                       Instrument(sigma_offset, sigma_ppm, sigma_angle))
    options = SolveOptions(solver=solver, svd_threshold=svd_threshold,
                           sigma_offset=sigma_offset, sigma_ppm=sigma_ppm,
                           sigma_angle=sigma_angle, angle_weight=angle_weight,
                           range_weight=range_weight, instruments=per_station, reject=reject)
    try:
        result = adjust(net, options)
        refuse_untestable(result, reject, str(input), "solve")  # before anything is written
        # nothing replaced without --force (once the network is found good)
        earlier = refuse_earlier_results("--out", out_dir, RESULT_FILES, force,
                                         "give another --out")
        replaced = list(earlier)
        held = refuse_stored(input, stored, "solve", force) if session else None
        replaced += [f"{input} /results/solve ({held})"] if held else []
        mc = monte_carlo(result, options, monte_carlo_runs, seed) if monte_carlo_runs else None
    except NetworkError as exc:
        raise network_input_error(exc, net, str(input), session, thin) from None
    result.warnings[:0] = excluded + thin
    summary = {"input": str(input), "volmap_version": __version__, **result.summary(),
               "sigma_offset_mm": sigma_offset, "sigma_ppm": sigma_ppm,
               "sigma_angle_arcsec": sigma_angle, "angle_weight": angle_weight,
               "range_weight": range_weight,
               "air": air if air == "tracker" else f"edlen (modified Edlén, {wavelength:g} nm)",
               "instruments": str(instruments) if instruments else None,
               "svd_threshold": svd_threshold if solver == "svd" else None,
               "monte_carlo": mc.summary() if mc else None}
    if distance and table.distance_mode and distance != table.distance_mode:
        summary["warnings"].append(f"--distance {distance} overrides the file's "
                                   f"'# distance: {table.distance_mode}'")
    if out_dir.exists() and not out_dir.is_dir():
        raise CliError(f"--out {out_dir}: exists and is not a directory")
    try:
        written = write_results(result, out_dir, summary, monte_carlo=mc)
        remove_stale(out_dir, earlier, written)
        if session:
            store_in_session(input, written)
    except OSError as exc:
        raise CliError(f"--out {out_dir}: cannot write results: {exc.strerror or exc}") from None
    if as_json:
        click.echo(json.dumps(json_safe(summary), indent=2))
    else:
        _print_summary(summary, result, out_dir)
        if replaced:
            click.echo("replaced (--force): " + ", ".join(replaced))


def _with_refraction(table, net, wavelength: float, where: str):
    """The network with the air's refractive index at every distance reading (--air edlen)."""
    from dataclasses import replace

    import numpy as np

    from app.adjustment.network import DISTANCE
    from app.air import refractive_index

    frame = table.frame
    for column in ("temperature", "pressure", "humidity"):
        if column not in frame.columns:
            raise InputError(f"--air edlen needs a '{column}' column", path=where)
        missing = frame[column].isna().to_numpy()
        if missing.any():
            line = int(frame["line"].to_numpy()[np.flatnonzero(missing)[0]])
            raise InputError(f"--air edlen needs the air at every reading: '{column}' is empty",
                             path=where, line=line, column=column)
    try:
        n_rows = refractive_index(frame["temperature"].to_numpy(float),
                                  frame["pressure"].to_numpy(float),
                                  frame["humidity"].to_numpy(float), wavelength)
    except ValueError as exc:
        raise InputError(f"--air edlen: {exc}", path=where) from None
    by_line = dict(zip(frame["line"].to_numpy(int).tolist(), n_rows.tolist(), strict=True))
    n = np.array([by_line[int(line)] for line in net.obs_rows])
    n[net.obs_kind != DISTANCE] = 1.0
    return replace(net, refraction=n)


def _plan_sigmas(plan_text: str) -> dict:
    """The instrument sigma and distance kind the run's plan stated ([measure])."""
    import tomllib

    try:
        measure = tomllib.loads(plan_text or "").get("measure", {})
    except tomllib.TOMLDecodeError:
        return {}
    return {k: measure[k] for k in ("sigma_offset_mm", "sigma_ppm", "distance") if k in measure}


def _is_session(path: Path) -> bool:
    """An HDF5 file is a session (``volmap run`` / ``volmap import``), anything else a CSV."""
    if path.exists() and not path.is_dir():
        check_input(path)  # a FIFO or device would block the read below for ever
    try:
        with open(path, "rb") as f:
            return f.read(8) == b"\x89HDF\r\n\x1a\n"
    except OSError:
        return False  # the reader reports missing or unreadable files


def store_in_session(session: Path, written: list[Path]) -> None:
    """Keep the solve's tables in the session under /results/solve (observations untouched;
    re-solving replaces them)."""
    import pandas as pd

    from app.csvout import comment_lines
    from app.session import write_results as store

    arrays: dict = {}
    for path in written:
        if path.suffix == ".csv":
            frame = pd.read_csv(path, skiprows=comment_lines(path))
            arrays[path.stem] = {
                c: frame[c].to_numpy(float) if frame[c].dtype.kind in "fiub"
                else frame[c].fillna("").to_numpy(dtype=str) for c in frame.columns}
    summary = next(p for p in written if p.name == "summary.json").read_text(encoding="utf-8")
    store(session, "solve", arrays, attrs={"summary_json": summary})


def _print_summary(summary: dict, result, out_dir: Path) -> None:
    from app.adjustment.rejection import rejection_line

    console = Console()
    # user text (paths, ids, warnings naming them) is printed literally, never as rich markup
    table = Table(title=Text(f"volmap solve: {summary['input']}"), show_header=False)
    u = result.point_uncertainty[:, 3]
    rows = [
        ("points / stations / segments",
         f"{summary['points']} / {summary['stations']} / {summary['segments']}"),
        ("observations (rejected)",
         f"{summary['observations']} ({summary['rejected_observations']})"),
        ("unknowns / datum defect / redundancy",
         f"{summary['unknowns']} / {summary['datum_defect']} / {summary['redundancy']}"),
        ("solver", f"{summary['solver']}"
         + (f", dropped {summary['dropped_singular_values']} singular values"
            if summary["dropped_singular_values"] is not None else "")),
        ("iterations", f"{summary['iterations']} (converged: {summary['converged']})"),
        ("sigma0 / chi2 test", _chi2_text(summary)),
        ("RMS / max |distance residual|",
         f"{summary['rms_residual_mm'] * 1e3:.3f} / {summary['max_abs_residual_mm'] * 1e3:.3f} µm"),
        *_angle_rows(summary),
        ("flagged (|w| > 3.29)", str(summary["flagged_observations"])),
        ("max |correction|", f"{abs(result.correction).max() * 1e3:.3f} µm"),
        ("point u (1-sigma) median / max", f"{float(sorted(u)[len(u) // 2]) * 1e3:.3f} / "
         f"{u.max() * 1e3:.3f} µm"),
        ("condition number", f"{summary['condition_number']:.3g}"),
        ("written to", str(out_dir)),
    ]
    for key, value in rows:
        table.add_row(Text(key), Text(value))
    console.print(table)
    for entry in summary["rejected"]:
        console.print(rejection_line(entry), markup=False)
    for warning in summary["warnings"]:
        console.print(Text.assemble(("warning:", "yellow"), " ", str(warning)))


def _chi2_text(summary: dict) -> str:
    chi2 = summary["chi2_test"]
    if chi2["dof"] <= 0:
        return f"n/a (redundancy {chi2['dof']}: nothing to test)"
    verdict = "passed" if chi2["passed"] else "REJECTED"
    return (f"{summary['sigma0']:.3f} / {verdict} ({chi2['statistic']:.1f} in "
            f"[{chi2['lower_95']:.1f}, {chi2['upper_95']:.1f}])")


def _angle_rows(summary: dict) -> list[tuple[str, str]]:
    by_type = summary.get("residuals_by_type") or {}
    rows = []
    for kind in ("hz", "vt"):
        part = by_type.get(kind)
        if part:
            rows.append((f"RMS / max |{kind} residual|",
                         f"{part['rms_arcsec']:.3f} / {part['max_arcsec']:.3f} arcsec"))
    return rows
