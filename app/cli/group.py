"""The ``volmap`` click group and its entry point :func:`main`.

Every command lives in its own module of this package; this module only gathers them. Nothing
imports it back (tests/test_layering.py).
"""

from __future__ import annotations

import sys

import click

from app import __version__
from app.cli.demo import demo_command
from app.cli.locate import locate_command
from app.cli.map import map_command, predict_command
from app.cli.plan import plan_group
from app.cli.recheck import recheck_command
from app.cli.report import compare_command, history_command, report_command
from app.cli.run import run_command
from app.cli.session import export_command, import_command
from app.cli.sim import sim_command
from app.cli.solve import solve_command
from app.errors import VolmapError


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="volmap")
def cli() -> None:
    """volmap: volumetric error mapping of CMMs and machine tools with laser trackers."""


cli.add_command(solve_command)
cli.add_command(sim_command)
cli.add_command(locate_command)
cli.add_command(plan_group)
cli.add_command(import_command)
cli.add_command(export_command)
cli.add_command(run_command)
cli.add_command(demo_command)
cli.add_command(map_command)
cli.add_command(predict_command)
cli.add_command(report_command)
cli.add_command(compare_command)
cli.add_command(history_command)
cli.add_command(recheck_command)


_BLAS_LIMIT: list = []  # the threadpoolctl limit, kept for the life of the process


def _one_blas_thread() -> None:
    """One BLAS thread for the command, unless OPENBLAS_NUM_THREADS says otherwise. volmap's
    products are small (a few hundred parameters), and OpenBLAS's threads spin-wait: with its
    default two threads ``volmap demo`` took 10.4–11.8 s of CPU on busy cores, with one
    5.8–6.3 s (bench/cpu_tree.py, session 6); the outputs differ in the 12th digit
    (3e-12 relative: the order of floating-point sums).

    Two OpenBLAS libraries are in play: numpy's, loaded with numpy (before this runs), and
    scipy's own, loaded only when ``scipy.linalg`` is first imported, later, inside a command.
    threadpoolctl limits the libraries loaded when it is called; the variable, which OpenBLAS
    reads when it is loaded, sets the later ones (and those of the processes the command
    starts). Without it scipy's ran two threads: ``datum_summary``'s 27 ``gelsy`` solves of
    the demo took ~0.12 s of CPU each instead of 2 ms (bench/demo_time.py, session 7)."""
    import os

    if "OPENBLAS_NUM_THREADS" in os.environ or _BLAS_LIMIT:
        return
    os.environ["OPENBLAS_NUM_THREADS"] = "1"  # the libraries loaded from now on
    from threadpoolctl import threadpool_limits

    _BLAS_LIMIT.append(threadpool_limits(limits=1, user_api="blas"))  # those loaded already


def _replace_what_the_terminal_cannot_show() -> None:
    """Standard output and error write '?' for a character their encoding lacks, and standard
    input reads U+FFFD for bytes it cannot decode: with an ASCII terminal
    (``PYTHONIOENCODING=ascii``, a serial console) the µ of a summary was a UnicodeEncodeError
    traceback, exit 1, after the results were written, and a typed ``20.3 °C`` a
    UnicodeDecodeError in the middle of a run (session 10); the prompt now asks again. A UTF-8
    stream never meets one, so nothing changes there."""
    for stream in (sys.stdout, sys.stderr, sys.stdin):
        reconfigure = getattr(stream, "reconfigure", None)
        if reconfigure is not None and getattr(stream, "errors", "strict") == "strict":
            try:
                reconfigure(errors="replace")
            except (ValueError, OSError):  # a closed or detached stream: left as it is
                pass


def main(argv: list[str] | None = None) -> None:
    """Entry point: user errors print one line and exit 2, never a traceback."""
    import os

    from app import paths

    _one_blas_thread()
    _replace_what_the_terminal_cannot_show()
    try:
        # a damaged session HDF5 that never finishes reading is given up (app.paths)
        paths.READ_TIMEOUT_S = read_timeout(os.environ.get("VOLMAP_READ_TIMEOUT"))
        cli.main(args=argv, prog_name="volmap", standalone_mode=False)
    except click.exceptions.Abort:
        click.echo("volmap: aborted", err=True)
        sys.exit(130)
    except click.ClickException as exc:
        click.echo(f"volmap: error: {exc.format_message()}", err=True)
        sys.exit(2)
    except VolmapError as exc:
        click.echo(f"volmap: error: {_one_line(str(exc))}", err=True)
        sys.exit(exc.exit_code)
    except OSError as exc:  # a read-only folder, a full disk, ...: name the file, no traceback
        click.echo(f"volmap: error: {_os_error(exc)}", err=True)
        sys.exit(2)
    sys.exit(0)


READ_TIMEOUT_RANGE = (0.1, 86400.0)
"""VOLMAP_READ_TIMEOUT, s: a tenth of a second (a good read of the 0.24 MB test session takes
~0.06 s) to a day. Outside it every session read would be given up as damaged (``-1`` said
"did not finish in -0 s", session 10) or never."""


def read_timeout(text: str | None) -> float:
    """The session read limit from VOLMAP_READ_TIMEOUT (None: unset, 60 s).

    Raises
    ------
    VolmapError
        One line naming the variable, its value and the allowed range: not an ASCII decimal
        (app/cells.py's rule) or outside :data:`READ_TIMEOUT_RANGE`.
    """
    from app.cells import decimal

    if text is None:
        return 60.0
    value = decimal(text)
    lo, hi = READ_TIMEOUT_RANGE
    if value is None or not lo <= value <= hi:
        raise VolmapError(f"environment variable VOLMAP_READ_TIMEOUT='{text}': must be a "
                          f"number of seconds from {lo:g} to {hi:g} (unset: 60)")
    return value


def _one_line(text: str) -> str:
    """A message on one line: line breaks (from user text in it) shown as \\n."""
    return text.replace("\r", "\\r").replace("\n", "\\n")


def _os_error(exc: OSError) -> str:
    """``path: reason`` of an OSError (h5py's long messages shortened)."""
    from app.session import _reason

    where = exc.filename if exc.filename is not None else ""
    if exc.filename2 is not None:
        where = f"{where} -> {exc.filename2}"
    reason = _one_line(_reason(exc))
    return f"{where}: {reason}" if where else reason
