"""``volmap sim``: the machine (Modbus TCP) and tracker (line protocol) simulators in one process.

See docs/simulator.md. The heavy imports (numpy, pymodbus) happen inside the command, so that
registering it keeps ``volmap --help`` fast.
"""

from __future__ import annotations

import math
import signal
import sys
import time
from pathlib import Path

import click

from app.cells import not_a_number
from app.cli.options import DECIMAL, integer, number_text


class SimError(click.ClickException):
    """The simulator could not start (port in use, bad host); printed as one line, exit 2."""

    exit_code = 2


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def _triple(ctx: click.Context, param: click.Parameter, value: str | None):
    """``X,Y,Z`` (mm) to a tuple of three finite floats."""
    if value is None:
        return None
    numbers = tuple(number_text(p) for p in value.split(","))  # ASCII decimals (app/cells.py)
    if len(numbers) != 3 or not all(v is not None and math.isfinite(v) for v in numbers):
        raise click.BadParameter(f"expected X,Y,Z: three finite numbers in mm, got {value!r}")
    return numbers


def _faults(ctx: click.Context, param: click.Parameter, values: tuple[str, ...]):
    """Repeated ``NAME=RATE`` to ``{name: rate}`` (the last one of a name wins)."""
    from drivers.sim.world import check_faults

    out: dict[str, float] = {}
    for item in values:
        name, sep, rate = item.partition("=")
        if not sep or not name.strip() or not rate.strip():
            raise click.BadParameter(f"expected NAME=RATE, e.g. beam_break=0.05, got {item!r}")
        if number_text(rate) is None:
            raise click.BadParameter(f"{item!r}: rate {not_a_number(rate)}")
        try:
            out.update(check_faults({name: rate.strip()}))
        except ValueError as exc:
            raise click.BadParameter(_one_line(exc)) from None
    return out


TIME_SCALES = (1e-3, 1e6)
"""--time-scale: a thousandth to a million times real time (the demo runs at 1e4). Beyond, the
simulated seconds of a run overflow or never pass (1e308 and 1e-320 were served; session 10)."""
MAX_FEEDS = (1e-3, 1e5)
"""--max-feed, mm/s: a micrometre a second to 100 m/s (a machine tool's rapid is ~1000 mm/s)."""


def _time_scale(ctx: click.Context, param: click.Parameter, value: float) -> float:
    from drivers.sim.clock import check_scale

    try:
        value = check_scale(value)
    except ValueError as exc:
        raise click.BadParameter(_one_line(exc)) from None
    lo, hi = TIME_SCALES
    if not lo <= value <= hi:
        raise click.BadParameter(f"must be {lo:g} … {hi:g} (times real time), got {value:g}")
    return value


def _max_feed(ctx: click.Context, param: click.Parameter, value: float) -> float:
    if not (math.isfinite(value) and value > 0):
        raise click.BadParameter(f"must be a positive speed in mm/s, got {value}")
    lo, hi = MAX_FEEDS
    if not lo <= value <= hi:
        raise click.BadParameter(f"must be {lo:g} … {hi:g} mm/s, got {value:g}")
    return value


def _expansion(ctx: click.Context, param: click.Parameter, value: float) -> float:
    from procedures.machine import EXPANSION_PPM_PER_K

    lo, hi = EXPANSION_PPM_PER_K
    if not (math.isfinite(value) and lo <= value <= hi):
        raise click.BadParameter(f"must be an expansion coefficient in {lo:g} … {hi:g} ppm/K "
                                 f"(steel 11.5), got {value}")
    return value


def _port(ctx: click.Context, param: click.Parameter, value: int) -> int:
    if not 0 <= value <= 65535:
        raise click.BadParameter(f"must be 0..65535 (0: any free port), got {value}")
    return value


def _wait_until(stop_requested: list[int]) -> None:
    """Sleep until a signal handler has appended to ``stop_requested`` (tests replace this)."""
    while not stop_requested:
        time.sleep(0.1)


@click.command("sim")
@click.option("--host", default="127.0.0.1", show_default=True,
              help="Interface both servers listen on (0.0.0.0: every interface).")
@click.option("--machine-port", type=integer(), default=5020, show_default=True, callback=_port,
              help="Modbus TCP port of the machine, 0..65535 (0: any free port).")
@click.option("--tracker-port", type=integer(), default=5021, show_default=True, callback=_port,
              help="TCP port of the tracker line protocol, 0..65535 (0: any free port).")
@click.option("--machine-errors", "machine_errors", type=click.Path(path_type=Path),
              default=None, metavar="FILE",
              help="Error-model TOML file (docs/machine-sim.md); default: a built-in bridge CMM.")
@click.option("--fault", "faults", multiple=True, metavar="NAME=RATE", callback=_faults,
              help="Inject a fault with probability RATE in [0, 1] (repeatable): beam_break, "
              "garbled (tracker); drop, drop_reply, stuck, slow, fault, estop (machine).")
@click.option("--seed", type=integer(min=0), default=None, metavar="N",
              help="Seed of the noise, air drift and fault draws (default: fresh each run).")
@click.option("--tool-offset", "tool_offset", default=None, metavar="X,Y,Z", callback=_triple,
              help="Reflector offset from the tool reference point, mm (default 0,0,0).")
@click.option("--station", default=None, metavar="X,Y,Z", callback=_triple,
              help="Where the tracker stands, machine frame, mm (default -300,-300,-800).")
@click.option("--compensation", "compensation_file", type=click.Path(path_type=Path),
              default=None, metavar="FILE",
              help="Apply an exported compensation: a grid (grid.csv, grid.json) or a LinuxCNC "
              "set (ini-snippet.ini or its directory); docs/export-linuxcnc.md.")
@click.option("--time-scale", "time_scale", type=DECIMAL, default=1.0, show_default=True,
              metavar="N", callback=_time_scale,
              help="Run the simulated clock N times faster than real time: the machine moves at "
              "its feed in simulated seconds (100: a 10 min run of moves in 6 s).")
@click.option("--max-feed", "max_feed", type=DECIMAL, default=500.0, show_default=True,
              metavar="MM_S", callback=_max_feed,
              help="Fastest the simulated machine moves, mm/s: a move commanded faster (the "
              "machine file's [controller] feed) runs at this speed. Set it at or above the "
              "machine file's feed for the run to take what `volmap plan check` estimates.")
@click.option("--expansion-ppm-per-k", "expansion", type=DECIMAL, default=0.0,
              show_default=True, metavar="ALPHA", callback=_expansion,
              help="The simulated scales' expansion coefficient, ppm/K: they expand by "
              "ALPHA (T - 20 C) at the temperature the world simulates and reports (SIM:TEMP?, "
              "registers 36-39); 0: they do not. Give the machine file's [thermal] value for "
              "a run whose map is corrected to 20 C (docs/simulator.md).")
def sim_command(host: str, machine_port: int, tracker_port: int, machine_errors: Path | None,
                faults: dict[str, float], seed: int | None,
                tool_offset: tuple[float, float, float] | None,
                station: tuple[float, float, float] | None,
                compensation_file: Path | None = None, time_scale: float = 1.0,
                max_feed: float = 500.0, expansion: float = 0.0) -> None:
    """Serve a simulated machine (Modbus TCP) and tracker (line protocol) sharing one world.

    Prints both addresses, then runs until Ctrl-C or SIGTERM.
    """
    import numpy as np

    from drivers.sim.machine_model import ErrorModel
    from drivers.sim.thermal import ScaleTemperature
    from drivers.sim.world import DEFAULT_STATION, World, WorldStartError

    model = None
    from app.errors import InputError
    from app.paths import check_input

    for flag, given in (("--machine-errors", machine_errors), ("--compensation",
                                                                compensation_file)):
        if given is None or not given.exists() or (flag == "--compensation" and given.is_dir()):
            continue  # --compensation takes a folder of exported tables too
        try:
            check_input(given)  # a FIFO or device would block the read for ever
        except InputError as exc:
            raise click.BadParameter(str(exc), param_hint=f"'{flag}'") from None
    if machine_errors is not None:
        try:
            model = ErrorModel.from_file(machine_errors)
        except OSError as exc:
            raise click.BadParameter(
                f"{machine_errors}: cannot read: {exc.strerror or exc}",
                param_hint="'--machine-errors'",
            ) from None
        except ValueError as exc:
            raise click.BadParameter(_one_line(exc), param_hint="'--machine-errors'") from None

    compensation = None
    if compensation_file is not None:
        from drivers.sim.compensation import load_compensation

        try:
            compensation = load_compensation(compensation_file)
        except OSError as exc:
            raise click.BadParameter(
                f"{compensation_file}: cannot read: {exc.strerror or exc}",
                param_hint="'--compensation'",
            ) from None
        except (ValueError, KeyError) as exc:
            raise click.BadParameter(_one_line(exc), param_hint="'--compensation'") from None

    world = World(
        model=model,
        tool_offset=tool_offset or (0.0, 0.0, 0.0),
        station=station or DEFAULT_STATION,
        faults=faults,
        seed=seed,
        host=host,
        machine_port=machine_port,
        tracker_port=tracker_port,
        time_scale=time_scale,
        max_feed=max_feed,
        temperature=ScaleTemperature(expansion_ppm_per_k=expansion),
    )

    world.machine.compensation = compensation
    stop_requested: list[int] = []

    def request_stop(signum: int, frame: object) -> None:
        stop_requested.append(signum)

    previous = {sig: signal.signal(sig, request_stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            addresses = world.start()
        except WorldStartError as exc:
            raise SimError(_one_line(exc)) from None
        try:
            click.echo(f"machine: {addresses.machine_url}")
            click.echo(f"tracker: {addresses.tracker_url}")
            sys.stdout.flush()
            active = ", ".join(f"{k}={v:g}" for k, v in world.faults.items() if v > 0)
            if compensation is not None:
                click.echo(f"volmap sim: compensation active: {compensation.kind} from "
                           f"{compensation_file}", err=True)
                grid_t = getattr(compensation, "tool_offset", None)
                if grid_t is not None and not np.allclose(grid_t, world.tool_offset):
                    click.echo(f"volmap sim: warning: the grid is for tool offset "
                               f"{tuple(grid_t)} mm, the reflector is at "
                               f"{tuple(world.tool_offset.tolist())} mm", err=True)
            clock = "" if time_scale == 1 else f"; clock {time_scale:g} x real time"
            clock += f"; feed at most {max_feed:g} mm/s"
            click.echo(f"volmap sim: running (faults: {active or 'none'}{clock}); "
                       "Ctrl-C or SIGTERM stops it", err=True)
            _wait_until(stop_requested)
        finally:
            world.stop()
        click.echo("volmap sim: stopped", err=True)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
