"""What every writer receives (reports/export/base.py) against its docstrings (fast).

``CompensationInput``: user text that would start a new line is refused (defence in depth,
app/textcheck.py), a component's values in increasing position, the compensation positions
(travel at the pitch, both ends included); the override and state notes every header carries,
in their order; ``comment_text`` for one-line controller comments (ASCII: '?' for anything
outside printable ASCII). No error map, no fit: well under a CPU-second (docs/testing.md).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from reports.export.base import (
    AXES,
    POSITIONING,
    ROTATIONS,
    SQUARENESS,
    STATE_NOTES,
    TRANSLATIONS,
    CompensationInput,
    ExportError,
    comment_text,
    override_note,
    state_notes,
)


def hand_input(name="Mill", rows=(), **fields) -> CompensationInput:
    comps = pd.DataFrame(list(rows), columns=["axis", "position", "component", "value", "u"])
    return CompensationInput(name, {"X": (0.0, 400.0), "Y": (-50.0, 250.0), "Z": (-200.0, 0.0)},
                             {"X": 100.0, "Y": 30.0, "Z": 200.0}, ("X", "Y", "Z"), (), comps, {},
                             lambda p, t: np.zeros_like(p), **fields)


def test_the_component_names() -> None:
    """ISO 230-1: EXX, EYY, EZZ the positioning; EX?, EY?, EZ? the translations, EA?, EB?,
    EC? the rotations of each axis; the squareness EC0Y, EB0Z, EA0Z."""
    assert AXES == ("X", "Y", "Z")
    assert POSITIONING == {"X": "EXX", "Y": "EYY", "Z": "EZZ"}
    assert TRANSLATIONS["Y"] == ("EXY", "EYY", "EZY")
    assert ROTATIONS["Z"] == ("EAZ", "EBZ", "ECZ")
    assert SQUARENESS == ("EC0Y", "EB0Z", "EA0Z")
    assert issubclass(ExportError, ValueError)


def test_a_component_in_increasing_position() -> None:
    rows = [("X", 200.0, "EXX", 0.2, 0.0), ("X", 0.0, "EXX", 0.0, 0.0),
            ("Y", 0.0, "EYY", 9.0, 0.0), ("X", 100.0, "EXX", 0.1, 0.0),
            ("X", 50.0, "EYX", 5.0, 0.0)]
    q, v = hand_input(rows=rows).component("EXX")
    assert q.tolist() == [0.0, 100.0, 200.0] and v.tolist() == [0.0, 0.1, 0.2]
    assert q.dtype == float and v.dtype == float
    # integer positions and values (a hand-made table) come back as floats
    q, v = hand_input(rows=[("Z", -100, "EZZ", 2, 0), ("Z", -200, "EZZ", 1, 0)]).component("EZZ")
    assert (q.dtype, v.dtype) == (np.float64, np.float64)
    assert q.tolist() == [-200.0, -100.0] and v.tolist() == [1.0, 2.0]
    with pytest.raises(ExportError) as err:
        hand_input(rows=rows).component("EZZ")
    assert str(err.value) == "the error map has no component EZZ"


def test_the_compensation_positions() -> None:
    """The travel at the pitch, both ends: X 0 … 400 at 100 (5), Y −50 … 250 at 30 (11), Z
    −200 … 0 at 200 (2)."""
    inp = hand_input()
    assert inp.positions("X").tolist() == [0.0, 100.0, 200.0, 300.0, 400.0]
    assert inp.positions("Y") == pytest.approx(np.arange(-50.0, 251.0, 30.0), abs=1e-12)
    assert inp.positions("Y").size == 11
    assert inp.positions("Z").tolist() == [-200.0, 0.0]


@pytest.mark.parametrize("name, notes, message", [
    ("a\nb", {}, "machine name contains a line feed (U+000A): refused, it would start a new "
                 "line in the controller file"),
    ("ok", {"thermal": "t\x1b"}, "note 'thermal' contains an escape (U+001B): refused, it would "
                                 "start a new line in the controller file"),
    ("ok", {"a": "fine", "b": "x\u2028"}, "note 'b' contains a line separator (U+2028): "
                                          "refused, it would start a new line in the controller "
                                          "file"),
])
def test_user_text_that_would_start_a_line_is_refused(name, notes, message) -> None:
    with pytest.raises(ExportError) as err:
        hand_input(name, notes=notes)
    assert str(err.value) == message
    assert err.value.__cause__ is None and err.value.__suppress_context__


def test_the_notes_every_header_carries() -> None:
    """The override statement, or ""; the state notes in STATE_NOTES' order (compensation,
    then thermal), empty ones left out."""
    assert STATE_NOTES == ("compensation", "thermal")
    inp = hand_input(notes={"thermal": "T", "override": "O", "other": "x", "compensation": "C"})
    assert override_note(inp) == "O" and state_notes(inp) == ["C", "T"]
    inp = hand_input(notes={"compensation": "", "thermal": "T"})
    assert override_note(inp) == "" and state_notes(inp) == ["T"]
    assert state_notes(hand_input()) == []


def test_comment_text() -> None:
    """One line: refused with a line break or control character; ASCII only: every character
    outside printable ASCII (32 … 126) is '?', TAB and DEL too."""
    assert comment_text("Mill µ 3 – a") == "Mill µ 3 – a"
    assert comment_text(42) == "42"
    assert comment_text("Mill µ\t~ \x7e", ascii_only=True) == "Mill ??~ ~"
    assert comment_text(" !~", ascii_only=True) == " !~"
    for text, what in (("a\rb", "a carriage return (U+000D)"), ("\x7f", "a DEL (U+007F)"),
                       ("a\u202e", "a bidirectional control (U+202E)")):
        with pytest.raises(ExportError) as err:
            comment_text(text, ascii_only=True)
        assert str(err.value) == (f"text contains {what}: refused, it would start a new line "
                                  "in the controller file")
        assert err.value.__suppress_context__
