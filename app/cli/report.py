"""``volmap report``, ``volmap compare`` and ``volmap history``: self-contained HTML for
technicians and QA (docs/reports.md). Heavy imports (plotly, h5py) happen inside the commands."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import click

from app.cli.options import DECIMAL
from app.errors import InputError


def _default_out(path: Path, suffix: str) -> Path:
    return path.with_name(f"{path.stem}.{suffix}.html")


def _write(out: Path, text: str) -> None:
    from reports.html import write_html

    try:
        write_html(out, text)
    except OSError as exc:
        raise InputError(f"cannot write the output: {exc.strerror or exc}", str(out)) from None


@click.command("report")
@click.argument("session", type=click.Path(path_type=Path))
@click.option("-o", "--output", "output", type=click.Path(path_type=Path), default=None,
              help="The HTML file (default: SESSION's folder / <name>.report.html, where an "
              "earlier report is replaced).")
@click.option("--force", is_flag=True, help="Replace an existing -o file (never SESSION).")
@click.option("--set", "settings", multiple=True, metavar="KEY=VALUE",
              help="The report's identification, over the plan's [report] table (repeatable): "
              "report_id, issue_date (YYYY-MM-DD), laboratory, laboratory_address, place, "
              "customer, customer_address, method (the laboratory's procedure), approved_by; "
              "what is not given is shown as 'not stated' (docs/reports.md).")
def report_command(session: Path, output: Path | None, force: bool,
                   settings: tuple[str, ...]) -> None:
    """One self-contained HTML report of SESSION: setup, residuals, error map, verdict."""
    from app.paths import check_input, guard_outputs
    from app.report_fields import parse_set
    from reports.html import session_report

    try:
        fields = parse_set(settings)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    if not session.exists():
        raise InputError("session file not found", str(session))
    check_input(session)
    out = output or _default_out(session, "report")
    guard_outputs([("-o", out)], [("SESSION", session)], force=force, replace=output is None)
    _write(out, session_report(session, fields))
    click.echo(f"volmap report: {out}")


def check_output(out: Path, inputs, force: bool) -> None:
    """Refuse an output that is one of this invocation's inputs (even with --force), a folder,
    or an existing file without --force (issue 11, rule 1)."""
    for path in inputs:
        p = Path(path)
        same = ((out.exists() and p.exists() and out.resolve() == p.resolve())
                or out.absolute() == p.absolute())
        if same:
            raise InputError("the output is an input of this command (never overwritten, "
                             "not even with --force)", str(out))
    if out.is_dir():
        raise InputError("the output is a folder; name an HTML file", str(out))
    # a dangling link counts as an earlier output (exists() follows it; session 10)
    if (out.exists() or out.is_symlink()) and not force:
        raise InputError("the output exists (--force replaces it)", str(out))


def _alpha(ctx, param, value: float) -> float:
    if not (math.isfinite(value) and 0.0 < value <= 0.5):
        raise click.BadParameter(f"{value!r} is not a false-alarm rate in (0, 0.5]")
    return value


def _no_k(ctx, param, value):
    if value is not None:
        raise click.BadParameter("-k is gone: compare decides with a stated false-alarm rate, "
                                 "--alpha (default 0.01)")
    return value


@click.command("compare")
@click.argument("a", type=click.Path(path_type=Path))
@click.argument("b", type=click.Path(path_type=Path))
@click.option("-o", "--output", "output", type=click.Path(path_type=Path), default=None,
              help="Also write the comparison as a self-contained HTML file.")
@click.option("--force", is_flag=True, help="Replace an existing --output file (never A or B).")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
@click.option("--machine", "machine_path", type=click.Path(path_type=Path), default=None,
              help="Machine file whose tolerances apply (default: A's, else B's session); "
              "must name the maps' machine.")
@click.option("--alpha", "alpha", type=DECIMAL, default=0.01, show_default=True,
              callback=_alpha, help="False-alarm rate of each test: an unchanged machine is "
              "called changed by the chi2 tests with probability alpha, and worse (exit 1) with "
              "probability alpha/2.")
@click.option("--order-as-given", "order_as_given", is_flag=True,
              help="Compare A and B as given even when A's run started after B's (refused "
              "otherwise: A is the earlier map, worse / improved read B against A).")
@click.option("--allow-shared-readings", "allow_shared_readings", is_flag=True,
              help="Compare sessions that share more than 1 % of their readings (a session "
              "resumed or copied and partly measured again; refused otherwise: the tests take "
              "A and B as independent), stating what they share.")
@click.option("-k", "--k", "k", type=str, default=None, hidden=True, expose_value=False,
              callback=_no_k)
def compare_command(a: Path, b: Path, output: Path | None, force: bool, as_json: bool,
                    machine_path: Path | None, alpha: float, order_as_given: bool,
                    allow_shared_readings: bool) -> None:
    """Did the machine change between the error maps A (earlier) and B (later), sessions or
    model.json? Refused: A and B the same map or the same readings, or sessions sharing more
    than 1 % of their readings (unless --allow-shared-readings); A measured after B (unless
    --order-as-given).

    Verdict "unchanged", "changed: improved", "changed: worse" or "changed (size not
    significantly different)" (docs/reports.md): worse / improved when the volumetric max or RMS
    grew / shrank beyond z_{1-alpha/4} u_comb (false alarm at most alpha/2 each way). Exit
    status 0 unchanged, improved or not significantly different, 1 worse (or a change beyond
    its tolerance that is not significantly smaller), 2 bad input.
    """
    from reports.compare import compare_html, compare_paths, headline, public

    inputs = [a, b] + ([machine_path] if machine_path is not None else [])
    if output is not None:
        check_output(output, inputs, force)
    result = compare_paths(a, b, alpha=alpha, machine_path=machine_path,
                           order_as_given=order_as_given,
                           allow_shared_readings=allow_shared_readings)
    if output is not None:
        _write(output, compare_html(result))
    if as_json:
        from app.output import json_safe

        click.echo(json.dumps(json_safe(public(result)), indent=2))
    else:
        click.echo(f"volmap compare: {headline(result)}")
        v = result["volumetric"]
        click.echo(f"  volumetric error in the measured region (tool offset 0): max "
                   f"{v['grid_max_a']:.2f} -> {v['grid_max_b']:.2f} µm (u_comb "
                   f"{v['u_comb_of_max']:.2f} µm); largest change of the error vector "
                   f"{v['change_max']:.2f} µm")
        g = result["global_test"]
        click.echo(f"  global test: chi2 {g['statistic']:.1f} on {g['dof']} dof, p = "
                   f"{g['p_value']:.2g}; {result['attribution']['components_tested']} "
                   "components tested one by one")
        if result["left_out"]:
            click.echo("  not compared: " + ", ".join(result["left_out"]))
        if output is not None:
            click.echo(f"  written to {output}")
    if result["exit_status"]:
        sys.exit(result["exit_status"])


@click.command("history")
@click.argument("paths", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("-o", "--output", "output", type=click.Path(path_type=Path),
              default=Path("history.html"), show_default=True, help="The HTML file.")
@click.option("--force", is_flag=True, help="Replace an existing --output file (never an "
              "input).")
@click.option("--json", "as_json", is_flag=True, help="Print the key figures as JSON.")
def history_command(paths: tuple[Path, ...], output: Path, force: bool, as_json: bool) -> None:
    """Trend of key figures over the error maps of one machine (sessions or model.json)."""
    from reports.compare import history, history_html

    check_output(output, paths, force)
    h = history(paths)
    _write(output, history_html(h))
    if as_json:
        from app.output import json_safe

        click.echo(json.dumps(json_safe(h), indent=2))
    else:
        click.echo(f"volmap history: {len(h['maps'])} maps of {h['machine']} -> {output}")
