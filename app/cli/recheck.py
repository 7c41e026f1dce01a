"""``volmap recheck``: does a re-check map show what ``volmap export`` predicted?

The export prints what its 1-D tables leave "as a re-check map shows it" (the datum-free RMS
and max, ± U of the prediction). This command takes those printed numbers and the re-check
map (a session measured with the tables loaded, ``volmap run --compensation on``, and mapped)
and gives the re-check verdict of reports/recheck.py: each figure within k √(u_p² + u_r²),
u_r the re-check map's own 1σ (review 3, finding 13). Exit 0 agrees, 1 differs, 2 bad input.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import click

from app.cli.options import DECIMAL
from app.errors import InputError


def figure_flag(text: str, flag: str) -> tuple[float, float]:
    """``--rms VALUE,U`` / ``--max VALUE,U`` (µm, as the export prints them: the figure and
    its U = 2u): the figure and its 1σ in mm.

    Raises
    ------
    InputError
        One line naming the flag and why.
    """
    from app.cells import decimal, not_a_number

    parts = text.split(",")
    if len(parts) != 2:
        raise InputError(f"{flag} {text}: expected VALUE,U (µm, as volmap export prints "
                         f"'RMS 5.39 +- 0.12 um'), got {len(parts)} part(s)")
    values = []
    for what, part in zip(("VALUE", "U"), parts, strict=True):
        value = decimal(part)
        if value is None or not math.isfinite(value):
            raise InputError(f"{flag} {text}: {what}: {not_a_number(part)}")
        if not 0.0 < value < 1e6 and not (what == "VALUE" and value == 0.0):
            raise InputError(f"{flag} {text}: {what} must be " + (
                "at least 0" if what == "VALUE" else "above 0") + " and below 1e6 µm")
        values.append(value)
    return values[0] * 1e-3, values[1] / 2.0 * 1e-3


def recheck_datum(path: Path) -> tuple[dict, dict | None, str]:
    """The re-check map's datum-free figures at tool offset 0 over its measured region
    (summary.json ``datum`` of a session; computed from a bare model.json as ``volmap map``
    does), that region (None: the travel) and its compensation state ("on", "not
    recorded"; "off" is refused)."""
    from app.machine_state import state_of
    from reports.data import load_map, measured_region

    src = load_map(path)
    state = state_of(src.data, str(path)).compensation
    if state == "off":
        raise InputError("was measured with the controller's compensation off (volmap run "
                         "--compensation off): not a re-check of loaded tables; give the map of "
                         "a run with --compensation on", str(path))
    region = measured_region(src.model, src.data)
    datum = (src.summary or {}).get("datum")
    keys = ("datum_free_rms_mm", "datum_free_u_rms_mm", "datum_free_max_mm",
            "datum_free_u_max_mm")
    if not isinstance(datum, dict) or not all(k in datum for k in keys):
        from app.errormap.datum import datum_summary

        pitch = (src.data.get("kinematics") or {}).get("pitch") or None
        datum = datum_summary(src.model, pitch, region)
    return datum, region, state


@click.command("recheck")
@click.argument("recheck", type=click.Path(path_type=Path))
@click.option("--rms", "rms", required=True, metavar="VALUE,U",
              help="The export's predicted datum-free RMS and its U, µm ('as a re-check map "
              "shows it ...: RMS 5.39 +- 0.12 um' gives 5.39,0.12).")
@click.option("--max", "peak", required=True, metavar="VALUE,U",
              help="The export's predicted datum-free max and its U, µm.")
@click.option("--alpha", "alpha", type=DECIMAL, default=0.001, show_default=True,
              help="False-alarm rate: a right prediction is called 'differs' with probability "
              "at most alpha.")
@click.option("--json", "as_json", is_flag=True, help="Print the verdict as JSON.")
def recheck_command(recheck: Path, rms: str, peak: str, alpha: float, as_json: bool) -> None:
    """Judge the re-check map RECHECK (a session or model.json measured with the export's
    tables loaded) against the export's prediction: each datum-free figure within
    k sqrt(u_p^2 + u_r^2), u_r RECHECK's own 1-sigma (docs/errormap.md, "A re-check's
    verdict"). Exit 0 agrees, 1 differs, 2 bad input."""
    from reports.recheck import recheck_verdict

    if not 0.0 < alpha <= 0.5:
        raise InputError(f"--alpha {alpha:g}: must be in (0, 0.5]")
    (r, u_r), (m, u_m) = figure_flag(rms, "--rms"), figure_flag(peak, "--max")
    datum, region, state = recheck_datum(recheck)
    try:
        v = recheck_verdict({"rms": r, "u_rms": u_r, "max": m, "u_max": u_m}, datum, alpha)
    except ValueError as exc:
        raise InputError(str(exc), str(recheck)) from None
    box = ("the travel" if region is None else ", ".join(
        f"{a} {lo:g}..{hi:g}" for a, (lo, hi) in region.items()) + " mm")
    t = datum.get("tool_offset_mm") or [0.0, 0.0, 0.0]
    where = (f"over the re-check's measured region {box} at tool offset "
             f"{', '.join(f'{x:g}' for x in t)} mm: the prediction must be for the same "
             "(volmap export's 'over ... (tool offset ...)')")
    note = ("" if state == "on" else "; the re-check map does not record its compensation "
            "state (volmap run --compensation on)")
    if as_json:
        click.echo(json.dumps({**v, "where": where, "compensation": state}, indent=2))
    else:
        click.echo(f"volmap recheck: {v['text']}")
        click.echo(f"  {where}{note}")
    raise SystemExit(0 if v["verdict"] == "agrees" else 1)


__all__ = ["figure_flag", "recheck_command", "recheck_datum"]
