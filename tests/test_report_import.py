"""The report of an imported session names its machine and checks its tolerances.

Through the real command line: the demo's readings exported to a measurement table without a
``# machine:`` line, imported (with and without ``volmap import --machine``), solved, mapped
(``volmap map --machine`` where the session holds no machine file) and reported. The rendered
header is read as text (tags stripped, entities decoded), as a reader sees it.
"""

from __future__ import annotations

import html
import io
import re
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import pytest

from app.cli import main

DEMO_MACHINE = "volmap demo CMM (simulated)"


def volmap(*args) -> tuple[int, str]:
    """``volmap ARGS`` through the real entry point; (exit status, stdout and stderr)."""
    buf = io.StringIO()
    with redirect_stdout(buf), redirect_stderr(buf), pytest.raises(SystemExit) as info:
        main([str(a) for a in args])
    code = info.value.code
    return (0 if code is None else int(code)), buf.getvalue()


def header_fields(page: Path) -> dict[str, str]:
    """The report header's rows (Machine, Date, …) and its verdict line, as text."""
    text = page.read_text(encoding="utf-8")
    head = text[text.index("<header>"):text.index("</header>")]
    rows = {html.unescape(k): html.unescape(re.sub(r"<[^>]+>", "", v)).strip()
            for k, v in re.findall(r"<tr><th>(.*?)</th><td>(.*?)</td></tr>", head)}
    verdict = re.search(r"<p>Verdict.*?</p>", head, re.S)
    rows["verdict"] = html.unescape(re.sub(r"<[^>]+>", " ", verdict.group(0))) if verdict else ""
    return rows


@pytest.fixture(scope="module")
def plain_csv(demo_run, tmp_path_factory) -> tuple[Path, Path]:
    """(the demo's readings as a table without a '# machine:' line, the demo's machine file)."""
    demo = demo_run(1).out
    root = tmp_path_factory.mktemp("import")
    full = root / "full.csv"
    assert volmap("export", demo / "session.h5", "--format", "csv", "-o", full)[0] == 0
    lines = [ln for ln in full.read_text(encoding="utf-8").splitlines()
             if not ln.startswith("# machine:")]
    plain = root / "plain.csv"
    plain.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return plain, demo / "machine.toml"


def test_unnamed_import_says_the_machine_is_not_recorded(plain_csv, tmp_path) -> None:
    csv, _machine = plain_csv
    session, page = tmp_path / "s.h5", tmp_path / "r.html"
    assert volmap("import", csv, "-o", session)[0] == 0
    code, out = volmap("report", session, "-o", page)
    assert code == 0, out
    machine = header_fields(page)["Machine"]
    assert machine.startswith("not recorded in the imported data"), machine
    assert "volmap import --machine" in machine


def test_import_mapped_with_machine_shows_it_and_its_tolerances(plain_csv, tmp_path) -> None:
    csv, machine = plain_csv
    session, page = tmp_path / "s.h5", tmp_path / "r.html"
    assert volmap("import", csv, "-o", session)[0] == 0
    assert volmap("solve", session)[0] == 0
    code, out = volmap("map", session)  # the session holds no machine file: said so
    assert code == 2 and "--machine" in out and "Traceback" not in out, out
    code, out = volmap("map", session, "--machine", machine)
    assert code == 0, out
    code, out = volmap("report", session, "-o", page)
    assert code == 0, out
    fields = header_fields(page)
    assert fields["Machine"].startswith(DEMO_MACHINE), fields
    assert "from the machine file the error map was made with" in fields["Machine"]
    # the demo machine's 15 µm volumetric tolerance is checked; the imported table has no plan,
    # but its metadata lines carry what the run recorded: the machine temperature and the
    # tracker scale u (review 3, finding 10), so the demo's 30 µm is proven beyond 15 µm
    assert "NO TOLERANCES" not in fields["verdict"].upper(), fields["verdict"]
    assert "U incomplete" not in fields["verdict"], fields
    assert "FAIL out of tolerance (proven): volumetric max" in " ".join(
        fields["verdict"].split()), fields
    assert fields["Source"].startswith("csv ")


def test_import_with_machine_keeps_it(plain_csv, tmp_path) -> None:
    from app.session import read_session

    csv, machine = plain_csv
    session, page = tmp_path / "s.h5", tmp_path / "r.html"
    code, out = volmap("import", csv, "-o", session, "--machine", machine)
    assert code == 0 and "machine file" in out, out
    assert read_session(session).machine_text == machine.read_text(encoding="utf-8")
    assert volmap("solve", session)[0] == 0
    code, out = volmap("map", session)  # no --machine: the session's own
    assert code == 0, out
    assert volmap("report", session, "-o", page)[0] == 0
    fields = header_fields(page)
    assert fields["Machine"] == DEMO_MACHINE, fields
    assert "U incomplete" not in fields["verdict"], fields  # its lines: finding 10


def test_import_refuses_a_bad_machine_file(plain_csv, tmp_path) -> None:
    csv, _machine = plain_csv
    bad = tmp_path / "plan.toml"
    bad.write_text('[plan]\nname = "not a machine"\n', encoding="utf-8")
    session = tmp_path / "s.h5"
    code, out = volmap("import", csv, "-o", session, "--machine", bad)
    assert code == 2 and out.count("\n") == 1 and "plan.toml" in out, out
    assert "Traceback" not in out and not session.exists()
    code, out = volmap("import", csv, "-o", session, "--machine", tmp_path / "missing.toml")
    assert code == 2 and "missing.toml" in out and not session.exists(), out
