"""The figures the docs quote are the ones the code gives (review 5, other finding 4).

Each number is read FROM the docs' text (a regex on README.md, docs/export-tables.md) and held
against what the code produces now, so that a doc gone stale fails: the seed-001 solve of the
README (in-process, about 1 s of CPU), and the demo's figures of docs/export-tables.md from the
session's one shared demo (tests/conftest.py; no other demo is run), its report and
compensation folders, plus one LinuxCNC volmapkins export of it (about 2 s). The opposite-sign
table of docs/export-tables.md is held by tests/test_demo.py.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from app.cli import main
from tests.test_compensation_table import export
from tests.test_report import compensation_rows

ROOT = Path(__file__).resolve().parents[1]


def flat(path: Path) -> str:
    """The text of ``path`` with every run of white space one blank (lines wrap anywhere)."""
    return " ".join(path.read_text(encoding="utf-8").split())


def found(pattern: str, text: str, where: str) -> re.Match:
    said = re.search(pattern, text)
    assert said, f"{where} no longer states the figure {pattern!r}"
    return said


def test_the_readme_states_what_seed001_solves_to(tmp_path: Path, capsys) -> None:
    """README.md's seed-001 paragraph: σ0, the global test's statistic and limit, the flagged
    readings, the flag limit and the expected count, with the command line it gives."""
    said = found(r"solve it with `(--distance [^`]+)`, the σ it was simulated with: this noise "
                 r"draw gives σ0 = ([\d.]+) and the two-sided global χ² test at 95 % (rejects|"
                 r"passes) it narrowly \(([\d.]+) (below|above) ([\d.]+), as one draw in 20 of "
                 r"a right σ is\), with (\d+) readings flagged at \|w\| > ([\d.]+) where 0\.1 % "
                 r"of the ([\d ]+) readings, (\d+), are expected by chance\)",
                 flat(ROOT / "README.md"), "README.md")
    flags, sigma0, verb, stat, side, bound, flagged, w, n, expected = said.groups()
    out = tmp_path / "s"
    with pytest.raises(SystemExit) as info:
        main(["solve", str(ROOT / "app" / "examples" / "seed001.csv"), *flags.split(),
              "--out", str(out)])
    assert info.value.code in (0, None), capsys.readouterr().err
    s = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    test = s["chi2_test"]
    assert f"{s['sigma0']:.3f}" == sigma0
    assert (verb == "passes") == test["passed"]
    assert f"{test['statistic']:.1f}" == stat
    limit = test["lower_95"] if side == "below" else test["upper_95"]
    assert f"{limit:.1f}" == bound
    assert (test["statistic"] < limit) == (side == "below")
    assert str(s["flagged_observations"]) == flagged
    assert s["flag_test"] == f"baarda |w| > {w}"
    assert s["observations"] == int(n.replace(" ", ""))
    assert round(0.001 * s["observations"]) == int(expected)


def test_export_tables_states_the_demos_figures(demo_run, tmp_path: Path, capsys) -> None:
    """docs/export-tables.md's demo figures: the map's own U and the volumetric max with its U
    (every export's README.txt), the table of what each format leaves (the report's
    "Compensation tables" rows, which tests/test_report.py holds equal to what volmap export
    prints; volmapkins by its own export), and the LinuxCNC set's "as a re-check map shows
    it" line (its INI snippet) with the predicted column of the closed-loop table."""
    demo = demo_run(1)
    assert demo.code == 0, demo.stderr
    docs = flat(ROOT / "docs" / "export-tables.md")
    where = "docs/export-tables.md"
    readmes = {p.parent.name: flat(p) for p in (demo.out / "compensation").glob("*/README.txt")}
    assert {"linuxcnc", "sinumerik", "heidenhain", "isg", "grid"} <= set(readmes)

    u_map = found(r"besides, of that size \(demo: ([\d.]+) µm;", docs, where).group(1)
    vol, vol_u = found(r'"its volumetric max there ([\d.]+) ± ([\d.]+) um \(U\)" on the demo',
                       docs, where).groups()
    for name, text in readmes.items():
        assert f"the map itself: U = 2u up to {u_map} um (k = 2)" in text, name
        assert f"its volumetric max there {vol} +- {vol_u} um (U)" in text, name

    rows = compensation_rows((demo.out / "report.html").read_text(encoding="utf-8"))

    def left(fmt: str) -> tuple[str, ...]:  # uncompensated RMS, max; left RMS, max
        return tuple(rows[fmt][4:8])

    table = {m.group(1): m.groups()[1:] for m in re.finditer(
        r"\| ([A-Za-z(): ,;.\-]+?) \| (positioning(?: \+ cross)?) \| ([\d.]+) / ([\d.]+) µm \| "
        r"([\d.]+) / ([\d.]+) µm", docs)}
    assert len(table) == 4, table
    trivkins = table.pop("LinuxCNC (trivkins)")
    assert trivkins[1:] == left("linuxcnc"), (trivkins, rows["linuxcnc"])
    (fanuc_row,) = [v for k, v in table.items() if k.startswith("FANUC")]
    assert fanuc_row[1:] == left("fanuc"), (fanuc_row, rows["fanuc"])
    fit = found(r"\| ([\d.]+) / ([\d.]+) µm \(the fit: ([\d.]+) / ([\d.]+), LinuxCNC's", docs,
                where).groups()
    assert fit[2:] == left("linuxcnc")[2:]  # FANUC's fit is LinuxCNC's lsq table
    both = table["SINUMERIK, HEIDENHAIN"][1:]
    assert both == left("sinumerik") == left("heidenhain"), both
    unc = found(r"\(uncompensated: ([\d.]+) / ([\d.]+) µm\)", docs, where).groups()
    assert unc == left("isg")[:2] == (left("linuxcnc")[0], vol)

    (kins,) = [v for k, v in table.items() if "volmapkins" in k]
    code, out, err = export(demo.out / "session.h5", tmp_path / "vk", "linuxcnc",
                            "--kinematics", "volmapkins", capsys=capsys)
    assert code == 0, err
    printed = found(r"volumetric error RMS ([\d.]+) um, max ([\d.]+) um; left by the tables: "
                    r"RMS ([\d.]+) um, max ([\d.]+) um", out + err, "volmap export").groups()
    assert kins[1:] == printed, (kins, printed)

    line = found(r"`(; as a re-check map shows it \(best-fit rigid motion removed\): RMS "
                 r"([\d.]+) \+- ([\d.]+) um, max ([\d.]+) \+- ([\d.]+) um \(U = 2u\))`", docs,
                 where)
    snippet = (demo.out / "compensation" / "linuxcnc" / "ini-snippet.ini").read_text(
        encoding="utf-8")
    assert line.group(1) in snippet, snippet
    rms, u_rms, peak, u_peak = line.groups()[1:]
    for what, raw, pred, u in (("RMS", left("linuxcnc")[2], rms, u_rms),
                               ("max", left("linuxcnc")[3], peak, u_peak)):
        assert f"| {what} | {raw} µm | {pred} ± {u} µm |" in docs, what
    assert rows["linuxcnc"][8:10] == [f"{rms} ± {u_rms}", f"{peak} ± {u_peak}"]
