"""Two small rules held at their edges (review 7 PL2, ID4).

- A plan's ``[measure]`` with ``sigma_offset_mm = 0`` and ``sigma_ppm = 0`` gives readings no
  sigma (the adjustment would divide by zero): refused naming the key; either one alone loads.
- ``css_string``: the text read back by CSS Syntax Level 3's string-token rules (§4.3.5: a
  string ends at the next unescaped quote; §4.3.7: a backslash and 1-6 hex digits, then one
  optional white space, is that code point) is the text itself, and nothing in it can end
  the string, the rule or the ``<style>`` element.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from app.errors import InputError
from procedures.plan import load_plan
from reports.identification import css_string
from tests.test_run import write_plan


@pytest.mark.parametrize(("offset", "ppm", "refused"), [
    (0.0, 0.0, True), (0.0, 0.15, False), (0.0001, 0.0, False)])
def test_readings_need_a_sigma(tmp_path: Path, offset, ppm, refused) -> None:
    plan = write_plan(tmp_path)
    text = plan.read_text(encoding="utf-8")
    text = text.replace("sigma_offset_mm = 0.0001", f"sigma_offset_mm = {offset}").replace(
        "sigma_ppm = 0.15", f"sigma_ppm = {ppm}")
    plan.write_text(text, encoding="utf-8")
    if refused:
        with pytest.raises(InputError, match="sigma_offset_mm and sigma_ppm are both 0: "
                                             "readings need a sigma") as info:
            load_plan(plan)
        assert str(plan) in str(info.value) or "plan.toml" in str(info.value)
    else:
        m = load_plan(plan).measure
        assert (m.sigma_offset_mm, m.sigma_ppm) == (offset, ppm)


def read_css_string(css: str) -> tuple[str, str]:
    """(the value of the string token at the start of ``css``, what follows it)."""
    assert css[0] in "\"'"
    quote, out, i = css[0], [], 1
    while i < len(css):
        c = css[i]
        if c == quote:
            return "".join(out), css[i + 1:]
        if c == "\\":
            m = re.match(r"[0-9a-fA-F]{1,6}[ \t\n]?", css[i + 1:])
            if m:
                out.append(chr(int(m.group(0).strip(), 16)))
                i += 1 + m.end()
                continue
            out.append(css[i + 1])
            i += 2
            continue
        assert c != "\n", "a newline ends a CSS string as a bad string"
        out.append(c)
        i += 1
    raise AssertionError("the string never ends")


@pytest.mark.parametrize("text", ['Report "A-1"', "back\\slash", "</style><script>x</script>",
                                  "a'b; } body { color: red", "Zürich 20 °C\n", "plain 2026-12"])
def test_a_css_string_reads_back_as_its_text(text) -> None:
    css = css_string(text)
    value, rest = read_css_string(css)
    assert value == text and rest == ""
    assert "<" not in css and "\n" not in css and css.count('"') == 2


def test_a_repeat_pass_measures_further_points_at_the_same_nominal(tmp_path: Path) -> None:
    """``repeats = 2``: every grid point is measured twice per station and offset; the second
    pass is the point ``<id>~2`` (one point id names one reading per segment; review 7 CA1),
    at the same commanded position, with its own stop key ``<id>:2``."""
    from procedures.calibration import calibration

    plan = write_plan(tmp_path)
    plan.write_text(plan.read_text(encoding="utf-8").replace("samples = 1\n",
                                                             "samples = 1\nrepeats = 2\n"),
                    encoding="utf-8")
    p = load_plan(plan)
    measures = [m.args for m in calibration(p, [s.id for s in p.stations])
                if m.command == "measure"]
    first = [m for m in measures if m["key"].startswith(f"{p.stations[0].id}/")]
    by_point = {m["point"]: m for m in first}
    assert len(by_point) == len(first)  # no point id twice in one station's pass
    ones = [k for k in by_point if "~" not in k]
    assert ones and sorted(f"{k}~2" for k in ones) == sorted(k for k in by_point if "~" in k)
    for k in ones:
        again = by_point[f"{k}~2"]
        assert (again["x"], again["y"], again["z"]) == (by_point[k]["x"], by_point[k]["y"],
                                                        by_point[k]["z"])
        assert by_point[k]["key"].endswith(":1") and again["key"].endswith(":2")


@pytest.mark.parametrize(("samples", "refused"), [(100_000, False), (100_001, True)])
def test_the_plans_samples_up_to_the_protocols_limit(tmp_path: Path, samples, refused) -> None:
    plan = write_plan(tmp_path)
    plan.write_text(plan.read_text(encoding="utf-8").replace("samples = 1\n",
                                                             f"samples = {samples}\n"),
                    encoding="utf-8")
    if refused:
        with pytest.raises(InputError, match=r"must be at most 100000 \(the tracker protocol's "
                                             r"limit\), not 100001"):
            load_plan(plan)
    else:
        assert load_plan(plan).measure.samples == samples
