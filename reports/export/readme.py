"""``README.txt`` of every export folder: the provenance of the tables beside it (review 2,
findings 3, 8, 20, 37).

Several controller files cannot carry a comment — HEIDENHAIN ``*.COM`` / ``*.CMA`` have none,
a LinuxCNC ``x-comp.txt`` stops being read at the first line that is not three numbers,
FANUC ``PITCH.TXT`` is a bare data backup — so this file is their only provenance: machine,
map (its model.json's SHA-256), session, date, units, the axis and sign convention, which nodes
are measured and which held, what the tables leave and of what, the thermal basis, the
compensation state the map was measured in, and the one-node test that confirms the sign.

It is text for the engineer, never loaded by a controller. User text (machine name, session
path, operator, serials) is written with every control character escaped
(:func:`app.textcheck.printable`: ``\\x1b``, ``\\u202e``) and cut at 200 characters, so it
cannot start a line, reorder the text around it or pass for anything but what it is. Pure
text building: :func:`readme_text` returns the text, the caller writes it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from reports.export.base import AXES, CompensationInput, override_note

README_NAME = "README.txt"
WIDTH = 78

#: What each file of a format is, and whether it can carry volmap's comments.
FILES: dict[str, dict[str, str]] = {
    "linuxcnc": {
        "x-comp.txt": "COMP_FILE of the X joint (COMP_FILE_TYPE = 1): 'nominal forward_trim "
                      "reverse_trim' per line, mm; NO COMMENT POSSIBLE (LinuxCNC stops reading "
                      "at the first line that is not three numbers): this README is its "
                      "provenance",
        "y-comp.txt": "COMP_FILE of the Y joint, as x-comp.txt",
        "z-comp.txt": "COMP_FILE of the Z joint, as x-comp.txt",
        "ini-snippet.ini": "the [JOINT_n] COMP_FILE lines to merge into the machine's INI "
                           "(comments: what squareness and the backlash leave)",
        "volmapkins.hal": "setp lines of volmapkins' matrix C (squareness)",
        "matrixkins.hal": "setp lines of matrixkins' matrix C (squareness)",
        "volmapkins.comp": "the volmapkins module's source, for halcompile --install",
    },
    "sinumerik": {
        "AX_EEC.INI": "leadscrew / measuring-system error compensation (MSEC, $AA_ENC_COMP), "
                      "with comments",
        "NC_CEC.INI": "sag / cross-error compensation (CEC, $AN_CEC), with comments",
    },
    "heidenhain": {
        "CONFIG.CMA": "the assignment table: which *.COM compensates which axis; NO COMMENT "
                      "POSSIBLE",
        "*.COM": "one compensation value table per argument axis (AXISPOS, one column per "
                 "compensated axis), mm; NO COMMENT POSSIBLE: this README is their provenance",
    },
    "fanuc": {
        "PITCH.TXT": "pitch error compensation data (N<10000 + point>P<value>); NO COMMENT "
                     "POSSIBLE: this README and PARAMETERS.TXT are its provenance",
        "PARAMETERS.TXT": "the parameters 3605#0, 3620-3627 to enter, with the summary",
    },
    "isg": {
        "volcomp.lis": "the Volumetric Compensation list (comments)",
        "volcomp.csv": "the error parameters, ISG CSV (comments)",
        "hochlauf-snippet.lis": "the lines for the startup list (comments)",
    },
    "grid": {
        "grid.csv": "the correction grid, CSV with '# key: value' lines",
        "grid.json": "the same grid as JSON",
    },
}


@dataclass(frozen=True)
class Provenance:
    """Where the tables come from (the command line's view; texts as given, escaped here).

    Attributes
    ----------
    source : str
        The session or model.json the export read.
    map_sha256 : str
        SHA-256 of the map's model.json text ("" if not known).
    session : mapping of str to str
        What the session records (started, operator, serials …); empty when not known.
    options : sequence of str
        The export's options with where each came from.
    written : str
        Date and time of the export, UTC.
    software : str
        volmap's version and commit.
    state : sequence of str
        The compensation state the map was measured in (app/machine_state.py
        compensation_statement); the thermal basis is ``inp.notes["thermal"]``.
    map_u : str
        What the map's own U is (app/export_claims.map_u_line): "left by the tables" is of
        the model, not of the machine.
    """

    source: str
    map_sha256: str = ""
    session: Mapping[str, str] = field(default_factory=dict)
    options: Sequence[str] = ()
    written: str = ""
    software: str = ""
    state: Sequence[str] = ()
    map_u: str = ""


def _safe(text: object) -> str:
    from app.textcheck import printable

    return printable(str(text))


def _ascii(text: str) -> str:
    """volmap's own words in ASCII (µ -> u, ± -> +-, … -> ...); user text is escaped apart."""
    return (text.replace("µ", "u").replace("±", "+-").replace("…", "...").replace("−", "-")
            .replace("×", "x").replace("²", "^2").replace("≤", "<="))


#: The session metadata README.txt names, in this order.
SESSION_KEYS = ("input", "started", "operator", "machine_serial", "tracker_maker",
                "tracker_model", "tracker_serial", "tracker_calibration", "plan", "compensation",
                "software")
"""``tracker_calibration``: the certificate as the map's rule reads it
(app/tracker_calibration.py ``Calibration.text``; review 3, finding 8)."""


def readme_text(inp: CompensationInput, fmt: str, files: Sequence[str], prov: Provenance,
                said: Mapping | None = None, extra: Sequence[str] = ()) -> str:
    """The README.txt of an export of ``fmt`` whose files are ``files`` (names).

    Parameters
    ----------
    said : mapping, optional
        What reports/export/stated.stated says of the 1-D tables (``lines``, ``warnings``,
        ``check``), stated_isg of ISG's (``lines``, ``warnings``); None for grid.
    extra : sequence of str
        Further statements (grid/ISG: what the volumetric tables hold and the one-node
        test).
    """
    from reports.export.sign import SIGNS

    basis = SIGNS[fmt]
    out: list[str] = []

    def section(title: str, statements: Sequence[str]) -> None:
        """One statement a line, not wrapped: each can be found with grep, as in the files'
        headers."""
        out.extend(["", title, "-" * len(title), *statements])

    name = _safe(inp.machine_name) or "(no name)"
    out += [f"volmap compensation tables: --format {fmt}, machine {name}"]
    out.append("=" * min(WIDTH, len(out[-1])))
    out.append("This file is the provenance of the files beside it; it is text for the "
               "engineer and not loaded by the controller.")
    session = [f"{k} {_safe(prov.session[k])}" for k in SESSION_KEYS if prov.session.get(k)]
    section("Machine, map, session", [
        f"machine: {name}",
        f"map: {_safe(prov.source)}" + (f"; its model.json SHA-256 {prov.map_sha256}"
                                        if prov.map_sha256 else ""),
        "session: " + ("; ".join(session) if session else "not named by the map "
                       "(export from the session to have it here)"),
        f"written: {prov.written} by {_safe(prov.software)}",
        *(f"option: {_safe(o)}" for o in prov.options),
    ])
    t = inp.tool_offset
    rng = inp.measured_range or {}
    section("Units and conventions", [_ascii(p) for p in (
        "units: mm; positions are the machine's own (commanded) axis positions, machine "
        f"coordinates; tool (reflector) offset of the tables {t[0]:g}, {t[1]:g}, {t[2]:g} mm.",
        "error = actual - nominal (ISO 230-2), correction = -error; a work-chain axis's own "
        "errors enter with a minus sign (it moves the workpiece). These files hold the "
        f"{basis.holds.upper()}: {basis.source}.",
        "measured range: " + (", ".join(f"{a} {rng[a][0]:g}..{rng[a][1]:g}" for a in AXES
                                        if a in rng) + " mm" if rng else "not stated")
        + "; the map is zero at its reference position "
        + ", ".join(f"{a} {(inp.reference or {}).get(a, 0.0):g}" for a in AXES) + " mm.")])
    stated_sign = [w.text.removeprefix("warning: ").replace("sign assumed", "SIGN ASSUMED", 1)
                   .replace("(README.txt of the export)", "(below)")
                   for w in (said or {}).get("warnings", ()) if "sign assumed" in w.text]
    sign = stated_sign or [
        f"SIGN ASSUMED ({basis.doc}): {basis.assumed} is not stated by the sources found; "
        "confirm with the one-node test (below) before use." if basis.assumed else
        _own_sign_line() if fmt == "grid" else
        f"sign: as the controller's own source states it ({basis.doc}, \"Sign\")."]
    sign += list((said or {}).get("check", ()))
    sign += [e for e in extra if e.startswith(("One-node test", "  "))]
    section("Sign", [_ascii(p) for p in sign])
    left = [*(said or {}).get("lines", ()),
            *(e for e in extra if not e.startswith(("One-node", "  ")))]
    lash = [p for p in left if p.startswith("[JOINT_n] BACKLASH")]
    section("What the tables hold and leave",
            [_ascii(p) for p in (*(p for p in left if p not in lash), prov.map_u) if p])
    if lash:
        section("Backlash ([JOINT_n] BACKLASH)", [_ascii(p) for p in lash])
    warned = [w.text for w in (said or {}).get("warnings", ()) if "sign assumed" not in w.text]
    if warned:
        section("Warnings", [_ascii(w) for w in warned])
    section("Thermal basis and compensation state",
            [_ascii(p) for p in (inp.notes.get("thermal", "THERMAL BASIS: not stated"),
                                 *prov.state, override_note(inp)) if p])
    section("Files", [f"{f}: {_describe_file(fmt, f)}" for f in files])
    return "\n".join(out).rstrip() + "\n"


def _own_sign_line() -> str:
    """The grid's sign: volmap's own format, whose files state it (review 3, finding 18)."""
    from reports.export.grid import SIGN

    return (f"sign: the file's own sign line (volmap's own format, no controller's source): "
            f"'# sign: {SIGN}' in grid.csv, \"sign\" in grid.json (docs/export-grid-isg.md).")


def _describe_file(fmt: str, name: str) -> str:
    known = FILES.get(fmt, {})
    if name in known:
        return known[name]
    if name.upper().endswith(".COM") and "*.COM" in known:
        return known["*.COM"]
    if name.upper().endswith(".CMA") and "CONFIG.CMA" in known:
        return known["CONFIG.CMA"]
    if name.upper().startswith("AX_EEC"):
        return FILES["sinumerik"]["AX_EEC.INI"]
    return "written by volmap"


__all__ = ["FILES", "README_NAME", "Provenance", "readme_text"]
