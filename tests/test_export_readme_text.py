"""README.txt of an export folder (reports/export/readme.py ``readme_text``) against what it
promises, written out by hand (fast).

The promises (the module's docstring, docs/export-tables.md "README.txt", review 2 findings 3,
8, 20, 37): a title naming the format and the machine, underlined to at most 78 characters;
sections "Machine, map, session", "Units and conventions", "Sign", "What the tables hold and
leave", "Backlash ([JOINT_n] BACKLASH)" (only when stated), "Warnings" (only when any but the
sign's), "Thermal basis and compensation state", "Files", each title underlined with "-", one
statement a line; user text (machine, source, session, options, software) with every control
character app/textcheck.py refuses escaped (TAB is allowed) and cut at 200 characters;
volmap's own words in ASCII (µ -> u, ± -> +-, … -> ..., − -> -, × -> x, ² -> ^2, ≤ -> <=).
No error map, no fit, no files: each test well under a CPU-second (mutation testing:
docs/testing.md).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from reports.export.base import CompensationInput
from reports.export.readme import FILES, README_NAME, Provenance, _describe_file, readme_text
from reports.export.stated import ExportWarning

TRAVEL = {"X": (0.0, 400.0), "Y": (0.0, 300.0), "Z": (-200.0, 0.0)}


def hand_input(name="Mill 7", **fields) -> CompensationInput:
    """A map with no components (README.txt reads only its name, tool offset, measured range,
    reference and notes)."""
    comps = pd.DataFrame(columns=["axis", "position", "component", "value", "u"])
    return CompensationInput(name, dict(TRAVEL), {a: 100.0 for a in "XYZ"}, ("X", "Y", "Z"), (),
                             comps, {}, lambda p, t: np.zeros_like(p), **fields)


FANUC_SIGN = ("warning: sign assumed (docs/export-fanuc.md): confirm with the one-node test "
              "before use (README.txt of the export); with the opposite sign the tables would "
              "leave RMS 15.12 µm")


def test_a_fanuc_readme_written_out() -> None:
    """Every section, in order, with the session's keys in SESSION_KEYS' order (an unknown key
    left out), the sign's warning moved into "Sign" (SIGN ASSUMED, "(below)"), the other
    warning into "Warnings", the backlash statement into its own section, the state and the
    override note after the thermal basis."""
    inp = hand_input(tool_offset=(1.0, -2.5, 30.0),
                     measured_range={"X": (150.0, 350.0), "Z": (-180.0, -20.0)},
                     reference={"X": 10.0, "Z": -5.5},
                     notes={"thermal": "thermal basis: 20 °C, k ± 1 ppm",
                            "override": "exported with --allow-undetermined"})
    prov = Provenance("sessions/s1", "ab" * 32,
                      {"operator": "Ann", "secret": "x", "started": "2026-12-22T08:00Z",
                       "software": "volmap 0.1"},
                      ["tables=lsq (default)", "interval=50 (--set)"], "2026-12-22T09:00Z",
                      "volmap 0.1 (abc123)", ["compensation: off when measured"],
                      "the map's U is of the model")
    said = {"lines": ["left by the tables: RMS 6.78 µm ± 0.1, max 20.79 µm … −1 × 2² ≤ 3",
                      "[JOINT_n] BACKLASH: not stated"],
            "warnings": [ExportWarning(FANUC_SIGN, "sign"),
                         ExportWarning("warning: FANUC's zero lies outside", "zero")],
            "check": ["One-node test: move to X 400 mm: X stands −8 µm"]}
    text = readme_text(inp, "fanuc", ["PITCH.TXT", "PARAMETERS.TXT", README_NAME], prov, said)
    assert text == "\n".join([
        "volmap compensation tables: --format fanuc, machine Mill 7",
        "==========================================================",
        "This file is the provenance of the files beside it; it is text for the engineer and "
        "not loaded by the controller.",
        "",
        "Machine, map, session",
        "---------------------",
        "machine: Mill 7",
        "map: sessions/s1; its model.json SHA-256 " + "ab" * 32,
        "session: started 2026-12-22T08:00Z; operator Ann; software volmap 0.1",
        "written: 2026-12-22T09:00Z by volmap 0.1 (abc123)",
        "option: tables=lsq (default)",
        "option: interval=50 (--set)",
        "",
        "Units and conventions",
        "---------------------",
        "units: mm; positions are the machine's own (commanded) axis positions, machine "
        "coordinates; tool (reflector) offset of the tables 1, -2.5, 30 mm.",
        "error = actual - nominal (ISO 230-2), correction = -error; a work-chain axis's own "
        "errors enter with a minus sign (it moves the workpiece). These files hold the "
        "CORRECTION: the data are the compensation amount the control adds; no public source "
        "found says that a positive value moves the axis in the positive direction.",
        "measured range: X 150..350, Z -180..-20 mm; the map is zero at its reference position "
        "X 10, Y 0, Z -5.5 mm.",
        "",
        "Sign",
        "----",
        "SIGN ASSUMED (docs/export-fanuc.md): confirm with the one-node test before use "
        "(below); with the opposite sign the tables would leave RMS 15.12 um",
        "One-node test: move to X 400 mm: X stands -8 um",
        "",
        "What the tables hold and leave",
        "------------------------------",
        "left by the tables: RMS 6.78 um +- 0.1, max 20.79 um ... -1 x 2^2 <= 3",
        "the map's U is of the model",
        "",
        "Backlash ([JOINT_n] BACKLASH)",
        "-----------------------------",
        "[JOINT_n] BACKLASH: not stated",
        "",
        "Warnings",
        "--------",
        "warning: FANUC's zero lies outside",
        "",
        "Thermal basis and compensation state",
        "------------------------------------",
        "thermal basis: 20 °C, k +- 1 ppm",
        "compensation: off when measured",
        "exported with --allow-undetermined",
        "",
        "Files",
        "-----",
        "PITCH.TXT: " + FILES["fanuc"]["PITCH.TXT"],
        "PARAMETERS.TXT: " + FILES["fanuc"]["PARAMETERS.TXT"],
        "README.txt: written by volmap",
    ]) + "\n"


def test_a_readme_with_nothing_stated() -> None:
    """No session, no measured range, no reference, no thermal note, no said: the sign from
    SIGNS (assumed for HEIDENHAIN), "THERMAL BASIS: not stated", no Backlash or Warnings
    section, no SHA-256 clause; ends with one LF."""
    text = readme_text(hand_input(), "heidenhain", ["X.COM"], Provenance("model.json"))
    assert text == "\n".join([
        "volmap compensation tables: --format heidenhain, machine Mill 7",
        "=" * 63,
        "This file is the provenance of the files beside it; it is text for the engineer and "
        "not loaded by the controller.",
        "", "Machine, map, session", "---------------------",
        "machine: Mill 7",
        "map: model.json",
        "session: not named by the map (export from the session to have it here)",
        "written:  by ",
        "", "Units and conventions", "---------------------",
        "units: mm; positions are the machine's own (commanded) axis positions, machine "
        "coordinates; tool (reflector) offset of the tables 0, 0, 0 mm.",
        "error = actual - nominal (ISO 230-2), correction = -error; a work-chain axis's own "
        "errors enter with a minus sign (it moves the workpiece). These files hold the ERROR: "
        "stated for the TNC 4xx (positive if the travel is too long), assumed for the "
        "MANUALplus 620 / TNC 640.",
        "measured range: not stated; the map is zero at its reference position X 0, Y 0, Z 0 "
        "mm.",
        "", "Sign", "----",
        "SIGN ASSUMED (docs/export-heidenhain.md): the sign of the *.COM values is not stated "
        "by the sources found; confirm with the one-node test (below) before use.",
        "", "What the tables hold and leave", "------------------------------",
        "", "Thermal basis and compensation state", "------------------------------------",
        "THERMAL BASIS: not stated",
        "", "Files", "-----",
        "X.COM: " + FILES["heidenhain"]["*.COM"]]) + "\n"
    assert "Backlash" not in text and "Warnings" not in text


def test_sourced_signs_and_the_grid_own_line() -> None:
    """LinuxCNC's sign is sourced (said's check lines follow it); the grid's is its own sign
    line; extra: the one-node lines (and indented ones) go to "Sign", the rest to what the
    tables hold."""
    said = {"lines": ["L1"], "warnings": [], "check": ["checked: one joint"]}
    text = readme_text(hand_input(), "linuxcnc", ["x-comp.txt"], Provenance("m"), said)
    sign = text.split("\nSign\n----\n")[1].split("\n\n")[0]
    assert sign == ("sign: as the controller's own source states it (docs/export-linuxcnc.md, "
                    "\"Sign\").\nchecked: one joint")
    assert "\nL1\n" in text
    extra = ["volumetric grid: 5 x 4 x 3", "One-node test: move to X 1 mm", "  expect 2 µm",
             "held: none"]
    text = readme_text(hand_input(), "grid", ["grid.csv"], Provenance("m"), None, extra)
    sign = text.split("\nSign\n----\n")[1].split("\n\n")[0]
    assert sign.split("\n") == [
        "sign: the file's own sign line (volmap's own format, no controller's source): '# sign: "
        "correction = -(actual - nominal); command nominal + correction' in grid.csv, \"sign\" "
        "in grid.json (docs/export-grid-isg.md).",
        "One-node test: move to X 1 mm", "  expect 2 um"]
    held = text.split("\nWhat the tables hold and leave\n------------------------------\n")[1]
    assert held.split("\n\n")[0] == "volumetric grid: 5 x 4 x 3\nheld: none"


def test_user_text_is_escaped_and_cut() -> None:
    """Control characters as escapes, at most 200 characters (the cut ending …); an empty
    machine name is "(no name)"; the title's underline is at most 78 characters."""
    inp = hand_input()
    object.__setattr__(inp, "machine_name", "M\x1bX\u202eY")  # past the input's own check
    prov = Provenance("s\n2", "", {"operator": "o" * 250}, ["a\tb\x85"], "w", "v\x00")
    lines = readme_text(inp, "fanuc", [], prov).split("\n")
    assert lines[0] == "volmap compensation tables: --format fanuc, machine M\\x1bX\\u202eY"
    assert lines[1] == "=" * 65 and len(lines[0]) == 65
    assert lines[6:11] == ["machine: M\\x1bX\\u202eY", "map: s\\x0a2",
                           "session: operator " + "o" * 199 + "…", "written: w by v\\x00",
                           "option: a\tb\\x85"]  # TAB is allowed (app/textcheck.py)
    lines = readme_text(hand_input("m" * 60), "fanuc", [], Provenance("s")).split("\n")
    assert len(lines[0]) == 112 and lines[1] == "=" * 78
    lines = readme_text(hand_input(""), "fanuc", [], Provenance("s")).split("\n")
    assert lines[0].endswith("machine (no name)") and lines[6] == "machine: (no name)"


@pytest.mark.parametrize("fmt, name, described", [
    ("heidenhain", "x.com", FILES["heidenhain"]["*.COM"]),
    ("heidenhain", "config.cma", FILES["heidenhain"]["CONFIG.CMA"]),
    ("heidenhain", "CONFIG.CMA", FILES["heidenhain"]["CONFIG.CMA"]),
    ("sinumerik", "AX_EEC_X1.INI", FILES["sinumerik"]["AX_EEC.INI"]),
    ("sinumerik", "ax_eec.ini", FILES["sinumerik"]["AX_EEC.INI"]),
    ("sinumerik", "NC_CEC.INI", FILES["sinumerik"]["NC_CEC.INI"]),
    ("linuxcnc", "x.com", "written by volmap"),
    ("linuxcnc", "a.cma", "written by volmap"),
    ("isg", "volcomp.lis", FILES["isg"]["volcomp.lis"]),
    ("nosuch", "PITCH.TXT", "written by volmap"),
])
def test_each_file_is_described(fmt, name, described) -> None:
    """The format's own names, *.COM and CONFIG.CMA of any case for HEIDENHAIN, AX_EEC* for
    SINUMERIK; anything else is "written by volmap"."""
    assert _describe_file(fmt, name) == described
