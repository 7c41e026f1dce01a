"""``volmap plan new`` and ``volmap plan check``: write a starter plan, check a plan.

Exit status of ``plan check``: 0 the plan is usable (warnings may be printed), 1 the plan is
valid but not usable (not solvable, degenerate station layout, or the predicted map's U = 2u
exceeds a tolerance of the machine file, so that no map made from it can prove conformance), 2 a
bad file or flag (one-line error naming file, key and line). See docs/plan-format.md.

The heavy imports (numpy, the adjustment) happen inside the commands, so that registering the
group keeps ``volmap --help`` fast.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import click

from app.errors import VolmapError


class PlanCliError(VolmapError):
    """A bad flag or output path (exit 2)."""


class PlanUnusable(VolmapError):
    """The plan is valid but cannot give a solvable network (exit 1)."""

    exit_code = 1


@click.group("plan")
def plan_group() -> None:
    """Calibration plans: write a starter plan, check a plan before measuring."""


@plan_group.command("new")
@click.argument("machine", type=click.Path(path_type=Path))
@click.option("-o", "--output", "output", required=True, type=click.Path(path_type=Path),
              help="The plan file to write (TOML).")
@click.option("--force", is_flag=True, help="Overwrite an existing PLAN.")
@click.option("--tracker-on", "tracker_on", type=click.Choice(["table", "floor"]), default=None,
              help="Where the tracker stands, and so the frame of the station positions: "
              "table (clamped to the table, moving with the workpiece; the default for a "
              "machine whose table carries axes, i.e. a work_chain) or floor (beside the "
              "machine or on a fixed table; the default for a bridge CMM). floor is refused "
              "for a moving table: the tracker would not see the table move.")
def new_command(machine: Path, output: Path, force: bool, tracker_on: str | None = None
                ) -> None:
    """Write a starter plan for the machine file MACHINE to PLAN (-o).

    Seed-000-like: 3 planes × 12 perimeter points inside the travel, three reflector offsets,
    five rough tracker stations at different heights, where --tracker-on puts them
    (docs/operator-guide.md, section 2). The plan names MACHINE relative to its own folder.
    """
    from app.errors import InputError
    from app.paths import guard_outputs
    from procedures.machine import load_machine
    from procedures.plan import load_plan, starter_plan, tracker_on_default

    config = load_machine(machine)
    tracker_on = tracker_on or tracker_on_default(config)
    if tracker_on == "floor" and config.work_chain:
        raise PlanCliError(f"--tracker-on floor: {machine}: the table carries "
                           f"{', '.join(config.work_chain)} (work_chain), and a tracker beside "
                           "the machine does not see the table move; put it on the table "
                           "(--tracker-on table)")
    guard_outputs([("-o", output)], [("MACHINE", machine)], force=True)  # never the machine
    if output.is_dir():
        raise PlanCliError(f"-o {output}: is a directory")
    # a dangling (or looping) link counts: exists() follows it and said no, and the link was
    # replaced without --force (every other writer refuses it: session 10)
    if (output.exists() or output.is_symlink()) and not force:
        raise PlanCliError(f"-o {output}: exists; use --force to overwrite it")
    folder = output.parent if str(output.parent) else Path(".")
    if not folder.is_dir():
        raise PlanCliError(f"-o {output}: folder {folder} does not exist")
    ref = _reference(machine, folder)
    text = starter_plan(config, ref, tracker_on)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{output.name}.", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise PlanCliError(f"-o {output}: cannot write ({exc.strerror or exc})") from None
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.chmod(tmp, 0o644 & ~_umask())  # mkstemp makes 0600; a plan is an ordinary file
        try:  # the starter must pass its own check (same folder, same ref)
            plan = load_plan(tmp)
        except InputError as exc:  # name the machine, not the hidden temporary file
            at = f" (line {exc.line} of the starter plan)" if exc.line else ""
            raise InputError(f"no starter plan fits this machine: {exc.message}{at}",
                             str(machine)) from None
        os.replace(tmp, output)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise PlanCliError(f"-o {output}: cannot write ({exc.strerror or exc})") from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    n = len(plan.grid.points)
    click.echo(f"wrote {output}: {len(plan.grid.planes)} planes × {n // len(plan.grid.planes)} "
               f"points, {len(plan.offsets)} reflector offsets, {len(plan.stations)} stations "
               f"({'on the table, in its frame' if tracker_on == 'table' else 'beside the machine'}"
               f") for {config.name!r}; next: volmap plan check {output}")


@plan_group.command("check")
@click.argument("plan", type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON.")
def check_command(plan: Path, as_json: bool) -> None:
    """Check the plan PLAN: travel, stops, duration, solvability, predicted uncertainty.

    Exit status 0: usable; 1: valid but not usable (unsolvable, degenerate stations, or the
    predicted map's U = 2u exceeds a tolerance: it could not prove conformance); 2: bad file.
    """
    from app.output import json_safe
    from procedures.plan import load_plan
    from procedures.predict import check_plan

    report = check_plan(load_plan(plan))
    certificate = tracker_calibration_today(plan)
    if as_json:
        click.echo(json.dumps(json_safe({**report.to_dict(),
                                         "tracker_calibration": certificate.as_dict()}),
                              indent=2, ensure_ascii=False))
    else:
        _print_report(report, certificate)
    if not report.usable:
        more = f" (and {len(report.problems) - 1} more)" if len(report.problems) > 1 else ""
        raise PlanUnusable(f"{plan}: plan is not usable: {report.problems[0]}{more}")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _reference(machine: Path, folder: Path) -> str:
    """MACHINE as the plan in ``folder`` should name it: relative if nearby, else absolute."""
    target = machine.resolve()
    try:
        rel = Path(os.path.relpath(target, folder.resolve()))
    except ValueError:  # another drive
        return target.as_posix()
    return rel.as_posix() if rel.parts[:3].count("..") < 3 else target.as_posix()


def _hours(seconds: float) -> str:
    """``40 s``, ``12 min``, ``1 h 36 min``."""
    if seconds < 90.0:
        return f"{seconds:.0f} s" if seconds >= 1.0 else f"{seconds:.2g} s"
    minutes = round(seconds / 60.0)
    return f"{minutes // 60} h {minutes % 60:02d} min" if minutes >= 60 else f"{minutes} min"


def tracker_calibration_today(plan: Path):
    """The plan's ``[tracker]`` certificate held against a run started today (the rule of the
    verdict, app/tracker_calibration.py: review 3, finding 8)."""
    import datetime

    from app.tracker_calibration import calibration

    return calibration({"started": datetime.date.today().isoformat()},
                       Path(plan).read_text(encoding="utf-8"))


def _print_report(report, certificate=None) -> None:
    d = report.to_dict()
    p = report.plan
    planes = len(p.grid.planes) or 1
    click.echo(f"plan {d['plan']} for {p.machine.name!r} ({d['machine']})")
    click.echo(f"  grid: {p.grid.pattern}, {d['grid_points']} points ({planes} plane(s)); "
               f"offsets: {', '.join(d['offsets'])}; {d['points']} nominal points")
    stations = ", ".join(d["station_ids"]) or f"none planned, {d['stations']} assumed"
    click.echo(f"  stations: {d['stations']} ({stations}); repeats {d['repeats']}")
    click.echo(f"  stops: {d['stops']} ({d['stops_per_station']} per station)")
    t = d["duration"]
    click.echo(f"  duration: about {_hours(d['duration_s'])} of machine time (moves "
               f"{_hours(t['move_s'])} at {t['feed_mm_s']:g} mm/s, the machine file's "
               f"[controller] feed; settle {_hours(t['settle_s'])}; measure "
               f"{_hours(t['measure_s'])}); placing the tracker and changing the reflector not "
               "included")
    click.echo(f"  solvable: {'yes' if d['solvable'] else 'NO'}: {d['solvability']['message']}")
    if d["predicted"] is not None:
        u = d["predicted"]
        click.echo(f"  predicted 1-sigma point uncertainty: median {u['u_median_mm'] * 1e3:.3f} "
                   f"µm, max {u['u_max_mm'] * 1e3:.3f} µm ({u['u_max_point']})")
    if d.get("predicted_map"):
        parts = [f"{m['method']} {m['volumetric_u_max_mm'] * 1e3:.3f} µm" if m["solvable"]
                 else f"{m['method']} not solvable" for m in d["predicted_map"]["methods"]]
        click.echo(f"  predicted map uncertainty (degree {d['predicted_map']['degree']}, largest "
                   f"1-sigma volumetric error at the points): {'; '.join(parts)}")
        used = next((m for m in d["predicted_map"]["methods"] if m["solvable"]), None)
        type_b = d["predicted_map"]["type_b"]
        if used is not None:
            sq = ", ".join(f"{k} {v * 1e6:.3g}" for k, v in used["squareness_u_rad"].items())
            u, noise = used["verdict_u_mm"] * 1e3, used["verdict_u_noise_mm"] * 1e3
            total = (f"; with the stated Type B terms ({', '.join(type_b['included'])}) "
                     f"{u:.3f} µm" if type_b["included"] else "")
            click.echo(f"  the verdict's u ({used['method']} map): volumetric (tool offset 0, "
                       f"measured region, worst direction) u (noise only) {noise:.3f} µm"
                       f"{total} (U = 2u {2 * u:.3f} µm); squareness {sq} µrad")
        if type_b["excluded"]:
            click.echo("  the predicted u excludes " + "; ".join(type_b["excluded"]))
        if any(e.startswith(("the machine temperature", "the tracker scale"))
               for e in type_b["excluded"]):
            click.echo("  (without the machine temperature and the tracker scale in its U the "
                       "verdict proves no length: 'undecided: U incomplete', docs/reports.md)")
    if certificate is not None:
        said = certificate.text() if certificate.fields else (
            "not stated ([tracker] certificate, calibrated_by, calibrated, calibration_due)")
        click.echo(f"  the tracker's calibration: {said}"
                   + (f" (a run today proves no length: 'undecided: U incomplete "
                      f"({certificate.gap})', docs/reports.md)" if certificate.gap else ""))
    for w in d["warnings"]:
        click.echo(f"warning: {w}")
    for problem in d["problems"]:
        click.echo(f"problem: {problem}")
    if not d["problems"]:
        click.echo("plan is usable")
