"""The report's own figures read back from its HTML, without a browser (review 7 HM2, HM7, HM8):
the verdict table's "U = 2u" cell is twice its "u (1σ)" cell (ISO 14253-1 with k = 2); the
setup's spread limit is the plan's ``std_limit_mm`` in µm; JSON inside ``<script>`` holds none
of the characters that can end or comment out the script."""

from __future__ import annotations

import json
import tomllib
from html.parser import HTMLParser

import pytest

from app.session import read_session
from reports.html import _Data, _sec_verdict, _verdict, safe_json, std_limit_rows


class Tables(HTMLParser):
    """The tables of an HTML text: header cells and rows of cell texts."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: list[dict] = []
        self._cell: list[str] | None = None

    def handle_starttag(self, tag, attrs) -> None:
        if tag == "table":
            self.tables.append({"header": [], "rows": []})
        elif tag == "tr":
            self.tables[-1]["rows"].append([])
        elif tag in ("td", "th"):
            self._cell = []

    def handle_endtag(self, tag) -> None:
        if tag in ("td", "th") and self._cell is not None:
            text = "".join(self._cell).strip()
            (self.tables[-1]["header"] if tag == "th" else self.tables[-1]["rows"][-1]).append(
                text)
            self._cell = None

    def handle_data(self, data) -> None:
        if self._cell is not None:
            self._cell.append(data)


def test_the_verdict_tables_U_is_twice_its_u(demo_run) -> None:
    d = _Data(read_session(demo_run(1).out / "session.h5"))
    parser = Tables()
    parser.feed(_sec_verdict(d, _verdict(d)))
    (t,) = [t for t in parser.tables if "U = 2u" in t["header"]]
    rows = [r for r in t["rows"] if r]
    assert rows
    iu, iU = t["header"].index("u (1σ)"), t["header"].index("U = 2u")
    for row in rows:
        u, U = float(row[iu]), float(row[iU])
        assert u > 0.01, row  # two decimals shown: far from zero
        assert U == pytest.approx(2 * u, abs=0.011), row  # each rounded to 0.005


def test_the_spread_limit_is_shown_in_micrometres(demo_run, tmp_path) -> None:
    s = read_session(demo_run(1).out / "session.h5")
    measure = tomllib.loads(s.plan_text)["measure"]
    limit_mm = measure.get("std_limit_mm", 0.002)
    (row, *_) = std_limit_rows(s)
    assert row[0] == "sample std limit (std_limit_mm), µm"
    assert float(row[1]) == pytest.approx(limit_mm * 1e3, abs=5e-4)
    assert limit_mm * 1e3 >= 1.0  # a value that mm and µm cannot both show


@pytest.mark.parametrize("text", ["</script><script>alert(1)</script>", "<!-- x", "a & b",
                                  "x\u2028y\u2029z", "<b>"])
def test_json_in_a_script_cannot_end_or_comment_it_out(text) -> None:
    out = safe_json({"note": text, "list": [text]})
    for bad in ("<", ">", "&", "/", "\u2028", "\u2029"):
        assert bad not in out, (bad, out)
    assert json.loads(out) == {"note": text, "list": [text]}
