"""CPU seconds of ``volmap demo`` per stage, and a check that its files are unchanged.

The demo runs in a child process (``python bench/demo_time.py --child ...``) that wraps the
demo's stages and records the CPU time (``time.process_time``: every thread of the process,
the simulators' included) spent in each, exclusive of the nested stages: the imports before the
command starts, the acquisition (``volmap run`` against the simulators), the solve, found −
true, the map, the demo's own table figures, the five writers, the report, the verdict, and
the rest. The stages' functions are wrapped when the command imports their modules, not
before, so the imports happen in the command's own order. The parent adds the child's total
CPU (user + sys, from ``os.wait4``), and then runs the plain command (``python -m app.cli
demo``, nothing wrapped) for the figure ``/usr/bin/time -f %U+%S`` would give.

With ``--base REV`` (e.g. ``main``) the baseline is REV's own code (``git archive`` into a
temporary tree, this venv's packages) run in the same invocation, alternating with this
tree's demos so that both sides see the same load; the least of ``--runs`` per stage counts.

With ``--before DIR`` (default ``/tmp/demo-before``): when DIR does not exist yet the demo is
run into it first (the baseline; its figures go to ``DIR.cpu.json``); then the demo is run into
``--out`` and the two are printed side by side, and every file of the two folders is compared:

- JSON (``model.json``, ``summary.json``, ``demo.json``, ``grid.json``) structurally, numbers
  to ``--rtol`` (default 1e-12 relative, for a change of float summation order);
- every other text file (CSVs, controller tables, ``report.html``, the journal) line by line,
  and where a line differs, number by number to ``--rtol``; in ``report.html`` each plotly
  figure (the data, layout and config of a ``Plotly.newPlot`` call) as JSON, structurally like
  the JSON files (key order aside: plotly.js reads objects by key), and the rest of the line as
  text;
- ``session.h5`` dataset by dataset and attribute by attribute (NaN equal to NaN);

after masking what differs between any two runs: the output folder's path, timestamps
(ISO 8601 and "YYYY-MM-DD HH:MM:SS UTC", the journal's and the session's host times and
elapsed seconds), 40-digit commit hashes, plotly's random element ids and the report's derived
id (``volmap-`` and 12 hex digits of the session file's digest). Exit status 1 when a
file differs. Wall time is printed but means little on a shared machine; compare CPU.

Usage: ``.venv/bin/python bench/demo_time.py [--seed 1] [--base REV] [--before DIR]
[--out DIR] [--runs N] [--json]``; ``--compare A B`` only compares two folders.

Measured 2026-12-22 on the shared 2-core machine (load 20-27), least of 2, CPU s: total 11.36
(commit d7317a8) -> 7.62; acquisition 3.36 -> 2.85, the demo's table figures 0.89 -> 0.18, the
five writers 1.24 -> 0.34, the report 2.53 -> 1.25, the verdict 0.21 -> 0.07, forked session
probes 0.42 -> 0.01; every output file unchanged. Session 8 (``--base main --runs 3 --rtol 0``,
load 8-17): the plain command 8.26 -> 4.35 s (docs/testing.md, "Session 8").
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: (module, attribute, stage) wrapped in the child; times are exclusive of nested stages.
STAGES = (
    ("app.cli.run", "execute", "acquisition (volmap run vs sim)"),
    ("app.cli.demo", "_solve", "solve"),
    ("app.cli.demo", "_compare", "found - true"),
    ("app.cli.map", "make_map", "map"),
    ("app.cli.demo", "_map_and_export", "demo's table figures"),
    ("app.compensation", "write", "export (5 writers)"),
    ("reports.html", "session_report", "report"),
    ("app.cli.demo", "_verdict", "verdict"),
)
ORDER = ["imports", *(s for *_, s in STAGES), "rest of the demo", "forked children",
         "interpreter exit", "outside the stages", "total (user+sys)",
         "plain volmap demo (user+sys)", "plain volmap demo (wall)"]


def child(out: str, seed: int, record: str, root: str) -> None:
    """Run the demo in this process with the stages wrapped; write the CPU per stage. ``root``:
    the source tree whose volmap runs (this one, or ``--base``'s)."""
    start = time.process_time()
    sys.path.insert(0, root)
    import importlib
    import importlib.abc

    stack: list[list[float]] = []  # per open stage: [start, time in nested stages]
    spent: dict[str, float] = {}

    def wrap(fn, stage):
        def timed(*args, **kwargs):
            stack.append([time.process_time(), 0.0])
            try:
                return fn(*args, **kwargs)
            finally:
                t0, nested = stack.pop()
                total = time.process_time() - t0
                spent[stage] = spent.get(stage, 0.0) + total - nested
                if stack:
                    stack[-1][1] += total
        return timed

    targets: dict[str, list[tuple[str, str]]] = {}
    for module, name, stage in STAGES:
        targets.setdefault(module, []).append((name, stage))

    def patch(mod) -> None:
        for name, stage in targets.get(mod.__name__, ()):
            if hasattr(mod, name):  # a stage an older tree does not have is not timed
                setattr(mod, name, wrap(getattr(mod, name), stage))

    class WrapOnLoad(importlib.abc.MetaPathFinder):
        """Wraps a stage's function when the CLI itself imports its module: importing them
        here first would load them (scipy's, pandas', plotly's imports) before the command
        starts, in another order than ``volmap demo`` does (session 7: scipy's OpenBLAS, loaded
        after the CLI limited BLAS to one thread, ran two; the eager imports here hid it)."""

        def find_spec(self, name, path, target=None):
            if name not in targets:
                return None
            for finder in sys.meta_path:
                if finder is self:
                    continue
                spec = finder.find_spec(name, path, target)
                if spec is not None:
                    exec_module = spec.loader.exec_module

                    def exec_and_patch(mod, exec_module=exec_module):
                        exec_module(mod)
                        patch(mod)
                    spec.loader.exec_module = exec_and_patch
                    return spec
            return None

    sys.meta_path.insert(0, WrapOnLoad())
    from app.cli.group import main

    spent["imports"] = time.process_time() - start  # the CLI's own imports (app.cli.group)
    demo = importlib.import_module("app.cli.demo")
    demo.run_demo = wrap(demo.run_demo, "rest of the demo")
    try:
        main(["demo", "--out", out, "--seed", str(seed), "--force"])
    except SystemExit as exc:
        if exc.code:
            raise
    import resource

    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    spent["forked children"] = kids.ru_utime + kids.ru_stime
    spent["_until exit"] = time.process_time()
    Path(record).write_text(json.dumps(spent), encoding="utf-8")


def run(out: Path, seed: int, root: Path = ROOT) -> dict:
    """One demo into ``out`` in a child process: CPU per stage and the child's total, s; then
    the same demo as the plain command (``python -m app.cli demo``, nothing wrapped): its
    user + sys CPU, the figure ``/usr/bin/time`` gives."""
    record = out.with_name(out.name + ".stages.json")
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, __file__, "--child", str(out), str(seed),
                             str(record), str(root)], cwd=root, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, env=_env())
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.monotonic() - t0
    err = proc.stderr.read() if proc.stderr else ""
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode:
        sys.exit(f"the demo into {out} failed (exit {proc.returncode}):\n{err[-3000:]}")
    spent = json.loads(record.read_text(encoding="utf-8"))
    record.unlink()
    total = usage.ru_utime + usage.ru_stime
    spent["interpreter exit"] = total - spent["forked children"] - spent.pop("_until exit")
    # interpreter start-up, click, this script's own imports and wrappers
    spent["outside the stages"] = total - sum(spent.values())
    spent["total (user+sys)"] = total
    spent["wall (the wrapped demo)"] = wall
    plain = out.with_name(out.name + ".plain")
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "demo", "--out", str(plain),
                             "--seed", str(seed), "--force"], cwd=root,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env=_env())
    _, status, usage = os.wait4(proc.pid, 0)
    spent["plain volmap demo (wall)"] = time.monotonic() - t0
    if os.waitstatus_to_exitcode(status):
        sys.exit(f"the plain demo into {plain} failed:\n{proc.stderr.read()[-3000:]}")
    shutil.rmtree(plain)
    spent["plain volmap demo (user+sys)"] = usage.ru_utime + usage.ru_stime
    return spent


def _env() -> dict[str, str]:
    """The demos' environment: this one without ``PYTHONDONTWRITEBYTECODE``, so that both
    trees run from the bytecode :func:`compiled` wrote, as an installed volmap does (session 8:
    with the variable set, every run compiled volmap's 108 modules again, 1.1 s CPU each)."""
    return {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def compiled(root: Path) -> None:
    """Byte-compile the tree ``root``'s packages (``__pycache__``, git-ignored) before the
    timed runs: the first run of a side then does not pay for it."""
    subprocess.run([sys.executable, "-m", "compileall", "-q", "-j", "1",
                    *[str(root / d) for d in ("app", "drivers", "procedures", "reports")]],
                   check=True, stdout=subprocess.DEVNULL, env=_env())


def best(out: Path, seed: int, runs: int, root: Path = ROOT) -> dict:
    """Per stage the smallest CPU time of ``runs`` demos into ``out`` (the last one stays)."""
    results = [run(out, seed, root) for _ in range(runs)]
    return least(results)


def least(results: list[dict]) -> dict:
    """Per stage the smallest of the runs' figures."""
    return {k: min(r.get(k, 0.0) for r in results) for k in {k for r in results for k in r}}


def base_tree(rev: str, into: Path) -> Path:
    """The source tree of git revision ``rev`` (``git archive``) in ``into``: the baseline
    runs its own code, with this venv's packages."""
    if into.exists():
        shutil.rmtree(into)
    into.mkdir(parents=True)
    archive = subprocess.run(["git", "archive", rev], cwd=ROOT, check=True,
                             capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    return into


# ---- the comparison ---------------------------------------------------------------------

_MASKS = [
    (re.compile(r"\d{4}-\d\d-\d\d[T ]\d\d:\d\d:\d\d(\.\d+)?( UTC|Z)?"), "<TIME>"),
    (re.compile(r"\b\d\d:\d\d:\d\d UTC"), "<TIME>"),  # the end of a span ("… – 10:05:35 UTC")
    (re.compile(r"\b[0-9a-f]{40}\b(\+modified)?"), "<COMMIT>"),
    (re.compile(r"not available \(not run from a git work tree[^)]*\)"), "<COMMIT>"),
    (re.compile(r"\b[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}\b"), "<UUID>"),
    # the derived report id: a digest of the session file, whose readings carry host times
    (re.compile(r"\bvolmap-[0-9a-f]{12}\b"), "<REPORT-ID>"),
]
#: JSON keys whose values are host times or durations (journal records, demo.json; a reading's
#: ``settle_s`` is the simulated time that passed while it settled, host time × the clock).
_TIME_KEYS = {"time", "created", "elapsed_s", "crc", "started", "modified", "written",
              "settle_s"}
_NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


def _mask(text: str, folder: Path) -> str:
    text = text.replace(str(folder), "<OUT>")
    for pattern, repl in _MASKS:
        text = pattern.sub(repl, text)
    return text


def _close(a: float, b: float, rtol: float) -> bool:
    if math.isnan(a) and math.isnan(b):
        return True
    return a == b or abs(a - b) <= rtol * max(abs(a), abs(b))


def _same_json(a, b, rtol: float, where: str, out: list[str]) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            out.append(f"{where}: keys {sorted(set(a) ^ set(b))}")
        for k in set(a) & set(b):
            if k not in _TIME_KEYS:
                _same_json(a[k], b[k], rtol, f"{where}.{k}", out)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append(f"{where}: length {len(a)} vs {len(b)}")
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            _same_json(x, y, rtol, f"{where}[{i}]", out)
    elif (isinstance(a, int | float) and isinstance(b, int | float)
          and not isinstance(a, bool) and not isinstance(b, bool)):
        if not _close(float(a), float(b), rtol):
            out.append(f"{where}: {a!r} vs {b!r}")
    elif a != b:
        out.append(f"{where}: {str(a)[:80]!r} vs {str(b)[:80]!r}")


def _same_line(a: str, b: str, rtol: float) -> bool:
    if _NUMBER.sub("#", a) != _NUMBER.sub("#", b):
        return False
    na, nb = _NUMBER.findall(a), _NUMBER.findall(b)
    return all(_close(float(x), float(y), rtol) for x, y in zip(na, nb, strict=True))


_NEWPLOT = re.compile(r'Plotly\.newPlot\(\s*"[^"]*",\s*')


def _split_figures(line: str) -> tuple[list[str], list]:
    """A line of HTML as its text between plotly figures and the figures' JSON values (the
    data, layout and config arguments of each ``Plotly.newPlot("id", data, layout, config)``)."""
    texts, values, at = [], [], 0
    decoder = json.JSONDecoder()
    for m in _NEWPLOT.finditer(line):
        if m.start() < at:
            continue
        texts.append(line[at:m.end()])
        at = m.end()
        args = []
        for _ in range(3):
            value, end = decoder.raw_decode(line, at)
            args.append(value)
            at = end
            while at < len(line) and line[at] in ", \t":
                at += 1
        values.append(args)
    texts.append(line[at:])
    return texts, values


def _same_figures(x: str, y: str, rtol: float, where: str, out: list[str]) -> bool:
    """Whether two lines holding plotly figures are the same: the text around the figures
    line-equal (numbers to rtol), the figures structurally (:func:`_same_json`)."""
    (tx, vx), (ty, vy) = _split_figures(x), _split_figures(y)
    if len(vx) != len(vy) or not all(_same_line(p, q, rtol) for p, q in zip(tx, ty,
                                                                            strict=False)):
        return False
    for i, (p, q) in enumerate(zip(vx, vy, strict=True)):
        _same_json(p, q, rtol, f"{where} figure {i + 1}", out)
    return True


def _same_text(a: str, b: str, rtol: float, out: list[str], name: str) -> None:
    la, lb = a.splitlines(), b.splitlines()
    if len(la) != len(lb):
        out.append(f"{name}: {len(la)} vs {len(lb)} lines")
        return
    for i, (x, y) in enumerate(zip(la, lb, strict=True)):
        if x == y:
            continue
        if x.startswith("{") and y.startswith("{"):  # a journal line
            try:
                _same_json(json.loads(x), json.loads(y), rtol, f"{name}:{i + 1}", out)
                continue
            except json.JSONDecodeError:
                pass
        if "Plotly.newPlot(" in x and _same_figures(x, y, rtol, f"{name}:{i + 1}", out):
            continue
        if not _same_line(x, y, rtol):
            out.append(f"{name}:{i + 1}: {x[:100]!r} vs {y[:100]!r}")
            if len(out) > 20:
                return


def _h5(path: Path, folder: Path) -> dict:
    import h5py
    import numpy as np

    items = {}
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            for k, v in obj.attrs.items():
                items[f"{name}@{k}"] = v
            if isinstance(obj, h5py.Dataset):
                items[name] = obj[()]
        for k, v in f.attrs.items():
            items[f"/@{k}"] = v
        f.visititems(visit)
    out = {}
    for k, v in items.items():
        if isinstance(v, bytes):
            v = v.decode("utf-8", "replace")
        if isinstance(v, str):
            v = _mask(v, folder)
        elif isinstance(v, np.ndarray) and v.dtype.kind in "SO":
            v = np.array([_mask(x.decode() if isinstance(x, bytes) else str(x), folder)
                          for x in v.ravel()])
        out[k] = v
    return out


def _same_h5(a: Path, b: Path, fa: Path, fb: Path, rtol: float, out: list[str]) -> None:
    import numpy as np

    ha, hb = _h5(a, fa), _h5(b, fb)
    if set(ha) != set(hb):
        out.append(f"session.h5: items {sorted(set(ha) ^ set(hb))}")
    for k in sorted(set(ha) & set(hb)):
        x, y = ha[k], hb[k]
        if k.rsplit("/", 1)[-1] in {"time"} or k.endswith(("@created", "@modified",
                                                             "@written", "@started")):
            continue
        if isinstance(x, str) and isinstance(y, str):
            if x.lstrip().startswith("{"):
                _same_json(json.loads(x), json.loads(y), rtol, f"session.h5 {k}", out)
            elif x != y:
                out.append(f"session.h5 {k}: {x[:80]!r} vs {y[:80]!r}")
            continue
        x, y = np.asarray(x), np.asarray(y)
        if x.dtype.kind == "U" or y.dtype.kind == "U":
            for i, (p, q) in enumerate(zip(x.ravel(), y.ravel(), strict=False)):
                if p != q:
                    try:
                        _same_json(json.loads(p), json.loads(q), rtol, f"session.h5 {k}[{i}]",
                                   out)
                    except json.JSONDecodeError:
                        out.append(f"session.h5 {k}[{i}]: {p[:80]!r} vs {q[:80]!r}")
            continue
        if x.shape != y.shape:
            out.append(f"session.h5 {k}: shape {x.shape} vs {y.shape}")
        elif x.dtype.kind == "f":
            if not np.allclose(x, y, rtol=rtol, atol=0.0, equal_nan=True):
                out.append(f"session.h5 {k}: max |diff| {np.nanmax(np.abs(x - y)):.3g}")
        elif not np.array_equal(x, y):
            out.append(f"session.h5 {k}: differs")


def compare(a: Path, b: Path, rtol: float) -> tuple[dict[str, str], list[str]]:
    """Per file of folder ``a``: "identical", "equal to rtol" or "DIFFERS"; and the details."""
    names = sorted({p.relative_to(a).as_posix() for p in a.rglob("*") if p.is_file()}
                   | {p.relative_to(b).as_posix() for p in b.rglob("*") if p.is_file()})
    verdicts, details = {}, []
    for name in names:
        pa, pb = a / name, b / name
        if not (pa.exists() and pb.exists()):
            verdicts[name] = "DIFFERS"
            details.append(f"{name}: only in {'one folder'}")
            continue
        if pa.read_bytes() == pb.read_bytes():
            verdicts[name] = "identical"
            continue
        found: list[str] = []
        if name.endswith(".h5"):
            _same_h5(pa, pb, a, b, rtol, found)
        else:
            ta = _mask(pa.read_text(encoding="utf-8"), a)
            tb = _mask(pb.read_text(encoding="utf-8"), b)
            if ta == tb:
                verdicts[name] = "identical (masked)"
                continue
            if name.endswith(".json"):
                _same_json(json.loads(ta), json.loads(tb), rtol, name, found)
            else:
                _same_text(ta, tb, rtol, found, name)
        verdicts[name] = "DIFFERS" if found else f"equal to rtol {rtol:g} (masked)"
        details += found
    return verdicts, details


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        child(sys.argv[2], int(sys.argv[3]), sys.argv[4], sys.argv[5])
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--before", type=Path, default=Path("/tmp/demo-before"))
    ap.add_argument("--out", type=Path, default=Path("/tmp/demo-after"))
    ap.add_argument("--base", metavar="REV", help="run the baseline from git revision REV "
                    "(e.g. main) in this run, alternating with this tree's demos")
    ap.add_argument("--runs", type=int, default=1, help="demos per side; the least CPU counts")
    ap.add_argument("--rtol", type=float, default=1e-12)
    ap.add_argument("--compare", nargs=2, type=Path, metavar=("A", "B"))
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.compare:
        verdicts, details = compare(*args.compare, args.rtol)
        for name, v in verdicts.items():
            print(f"{v:28s} {name}")
        print("\n".join(details))
        sys.exit(1 if details else 0)
    if args.out.exists():
        shutil.rmtree(args.out)
    if args.base:
        tree = base_tree(args.base, args.before.with_name(args.before.name + ".tree"))
        compiled(tree)
        compiled(ROOT)
        if args.before.exists():
            shutil.rmtree(args.before)
        pairs = [(run(args.before, args.seed, tree), run(args.out, args.seed))
                 for _ in range(args.runs)]  # alternating: the same load on both sides
        before, after = least([b for b, _ in pairs]), least([a for _, a in pairs])
        shutil.rmtree(tree)
    else:
        compiled(ROOT)
        record = args.before.with_name(args.before.name + ".cpu.json")
        if not args.before.exists():
            before = best(args.before, args.seed, args.runs)
            record.write_text(json.dumps(before, indent=1), encoding="utf-8")
        before = json.loads(record.read_text(encoding="utf-8")) if record.exists() else {}
        after = best(args.out, args.seed, args.runs)
    verdicts, details = compare(args.before, args.out, args.rtol)
    if args.json:
        print(json.dumps({"before": before, "after": after, "files": verdicts,
                          "differences": details}))
    else:
        print(f"volmap demo --seed {args.seed}: CPU s per stage (process_time, exclusive), "
              f"least of {args.runs}; load average now "
              f"{', '.join(f'{x:.1f}' for x in os.getloadavg())} (1, 5, 15 min)")
        side = f"base {args.base}" if args.base else "before"
        print(f"{'stage':36s} {side:>12s} {'after':>8s}")
        for k in [*ORDER, "wall (the wrapped demo)"]:
            b, a = before.get(k), after.get(k)
            print(f"{k:36s} {'' if b is None else f'{b:8.2f}':>12s} "
                  f"{'' if a is None else f'{a:8.2f}':>8s}")
        print(f"\nfiles of {args.out} against {args.before}:")
        for name, v in verdicts.items():
            print(f"  {v:32s} {name}")
        if details:
            print("DIFFERENCES:\n  " + "\n  ".join(details))
    sys.exit(1 if details else 0)


if __name__ == "__main__":
    main()
