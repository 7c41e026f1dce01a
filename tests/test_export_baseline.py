"""``volmap export --baseline OLD`` (app/export_baseline.py) against a simulated machine with a
known old table.

The simulated machine (its default errors) is mapped without compensation (``full``: its
LinuxCNC tables are the truth of what the whole compensation is). A LinuxCNC set written by
hand (trims at the export's nodes: a 20 µm bow on X, 12.5 ppm on Y, a 10 µm bow on Z, none of
them volmap's) is loaded into the simulator's controller (LinuxCNC's COMP_FILE rules,
drivers/sim/compensation.py) and the machine measured again (``--compensation on``): the
re-check map is the residual e − T_old. Its export ``--baseline`` the hand set must give the
tables of the full map, node by node, up to a constant per axis (neither map sees a
translation: both remove their measurement frame) and the two maps' noise; its increments
alone (``--increment``) differ from them by the old table.

SINUMERIK (no simulated controller loads it): hand-written AX_EEC.INI / NC_CEC.INI read by the
K3 rules (docs/export-sinumerik.md: point N at MIN + N·STEP) — the tables written with
``--baseline`` are the hand values plus the ``--increment`` tables, node by node.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from tests.test_closed_loop import run, volmap
from tests.test_machine_state import volmap as volmap_cap

BACKLASH = ("--set", "backlash=0")


def _old_trims(q: np.ndarray, axis: str) -> np.ndarray:
    """The hand-made old LinuxCNC trims (corrections, mm) at positions q of ``axis``."""
    if axis == "X":
        return -(20e-3 * ((q - 750.0) / 750.0) ** 2 - 5e-3)
    if axis == "Y":
        return -(12.5e-6 * q)
    return -(-10e-3 * ((q + 500.0) / 500.0) ** 2)


def _comp(folder: Path) -> dict[str, np.ndarray]:
    """The COMP_FILE tables of a volmap LinuxCNC set: axis -> (n, 3) nominal, forward, reverse
    (docs/export-linuxcnc.md: one table per joint, ``<axis>.comp`` beside the snippet)."""
    ini = (folder / "ini-snippet.ini").read_text(encoding="utf-8")
    files = re.findall(r"^COMP_FILE\s*=\s*(\S+)", ini, re.MULTILINE)
    assert len(files) == 3, ini
    return {a: np.loadtxt(folder / f) for a, f in zip("XYZ", files, strict=True)}


@pytest.fixture(scope="module")
def loop(tmp_path_factory) -> dict:
    root = tmp_path_factory.mktemp("baseline")
    full = run(root / "full", 3)
    volmap("export", full, "--format", "linuxcnc", "-o", root / "full_lc", *BACKLASH)
    tables = _comp(root / "full_lc")
    old = root / "old"
    old.mkdir()
    lines = ["[EMCMOT]", "COMP_FILE_TYPE = 1", ""]
    for j, a in enumerate("XYZ"):
        q = tables[a][:, 0]
        trim = _old_trims(q, a)
        (old / f"{a.lower()}.comp").write_text(
            "".join(f"{n:.6f} {t:.6f} {t:.6f}\n" for n, t in zip(q, trim, strict=True)))
        lines += [f"[JOINT_{j}]", f"COMP_FILE = {a.lower()}.comp", "COMP_FILE_TYPE = 1", ""]
    (old / "ini-snippet.ini").write_text("\n".join(lines))
    recheck = run(root / "recheck", 4, old / "ini-snippet.ini")
    return {"root": root, "full": full, "full_tables": tables, "old": old,
            "recheck": recheck}


def test_baseline_plus_increments_is_the_whole_compensation(loop) -> None:
    """Hand set + the re-check's increments = the full map's tables at the measured nodes, to
    1 µm after a constant per axis (measured: 0.21 µm); the increments alone are off by the
    old table (measured: 6.6 µm; > 5 µm); the file is the old trims + the increments' exactly
    (to the 6 decimals), at every node."""
    root = loop["root"]
    out = volmap("export", loop["recheck"], "--format", "linuxcnc", "-o", root / "new",
                 *BACKLASH, "--baseline", loop["old"])
    volmap("export", loop["recheck"], "--format", "linuxcnc", "-o", root / "inc", *BACKLASH,
           "--increment")
    new, inc, full = _comp(root / "new"), _comp(root / "inc"), loop["full_tables"]
    measured = json.loads((loop["full"].parent / "s.map" / "model.json").read_text())[
        "measured_range_mm"]
    worst_new, worst_inc = 0.0, 0.0
    for a in "XYZ":
        assert np.array_equal(new[a][:, 0], full[a][:, 0])
        # inside the measured range (beyond it the full map's tables hold their edge value,
        # the new ones keep the old table's shape plus the held increment)
        q = new[a][:, 0]
        inside = (q >= measured[a][0]) & (q <= measured[a][1])
        assert inside.sum() >= 7
        d = (new[a][:, 1] - full[a][:, 1])[inside]
        worst_new = max(worst_new, float(np.max(np.abs(d - d.mean()))))
        e = (inc[a][:, 1] - full[a][:, 1])[inside]
        worst_inc = max(worst_inc, float(np.max(np.abs(e - e.mean()))))
        # the file holds old + increment exactly (6 decimals)
        np.testing.assert_allclose(new[a][:, 1], inc[a][:, 1] + _old_trims(new[a][:, 0], a),
                                   rtol=0, atol=2.1e-6)
    print(f"baseline: |new - full| {worst_new * 1e3:.3f} um, |inc - full| "
          f"{worst_inc * 1e3:.3f} um")
    assert worst_new < 1.0e-3 and worst_inc > 5e-3, (worst_new, worst_inc)
    assert "EXPORTED WITH --baseline" in (root / "new" / "README.txt").read_text()
    assert "EXPORTED WITH --baseline" in (root / "new" / "ini-snippet.ini").read_text()
    assert f"baseline {loop['old']} (--baseline: the LinuxCNC COMP_FILE tables of" in out


def test_the_old_map_as_baseline(loop) -> None:
    """The old map given instead of its files: the tables = the full map's export + the
    increments, node by node."""
    root = loop["root"]
    volmap("export", loop["recheck"], "--format", "linuxcnc", "-o", root / "bymap", *BACKLASH,
           "--baseline", loop["full"])
    volmap("export", loop["recheck"], "--format", "linuxcnc", "-o", root / "inc2", *BACKLASH,
           "--increment")
    new, inc, full = _comp(root / "bymap"), _comp(root / "inc2"), loop["full_tables"]
    for a in "XYZ":
        np.testing.assert_allclose(new[a][:, 1], inc[a][:, 1] + full[a][:, 1], rtol=0,
                                   atol=2.1e-6)


K3 = """%_N_AX_EEC_INI
CHANDATA(1)
; hand-written
{enc}
M17
"""


def _k3_files(folder: Path, q: dict[str, np.ndarray], cec_pairs=(("Y", "X"),),
              names=("X1", "Y1", "Z1"), step_factor: float = 1.0) -> dict:
    """Hand SINUMERIK files: MSEC per axis, one CEC table per pair; the values (error, mm)."""
    folder.mkdir()
    values, enc, cec = {}, [], []
    for a, name in zip("XYZ", names, strict=True):
        v = 1e-3 * (np.arange(len(q[a])) % 3 - 1.0) * (1 + "XYZ".index(a))
        values[(a, a)] = v
        step = (q[a][1] - q[a][0]) * step_factor
        enc += [f"$AA_ENC_COMP[0,{n},{name}]={x:.6f}" for n, x in enumerate(v)]
        enc += [f"$AA_ENC_COMP_STEP[0,{name}]={step:g}", f"$AA_ENC_COMP_MIN[0,{name}]="
                f"{q[a][0]:g}", f"$AA_ENC_COMP_MAX[0,{name}]={q[a][0] + step * (len(v) - 1):g}",
                f"$AA_ENC_COMP_IS_MODULO[0,{name}]=0"]
    by = dict(zip("XYZ", names, strict=True))
    for t, (i, o) in enumerate(cec_pairs):
        v = 2e-3 * np.linspace(-1, 1, len(q[i])) ** 2
        values[(i, o)] = v
        cec += [f"$AN_CEC[{t},{n}]={x:.6f}" for n, x in enumerate(v)]
        cec += [f"$AN_CEC_INPUT_AXIS[{t}]=({by[i]})", f"$AN_CEC_OUTPUT_AXIS[{t}]=({by[o]})",
                f"$AN_CEC_STEP[{t}]={q[i][1] - q[i][0]:g}", f"$AN_CEC_MIN[{t}]={q[i][0]:g}",
                f"$AN_CEC_MAX[{t}]={q[i][-1]:g}", f"$AN_CEC_DIRECTION[{t}]=0",
                f"$AN_CEC_MULT_BY_TABLE[{t}]=0", f"$AN_CEC_IS_MODULO[{t}]=0"]
    (folder / "AX_EEC.INI").write_text(K3.format(enc="\n".join(enc)))
    (folder / "NC_CEC.INI").write_text(K3.replace("AX_EEC", "NC_CEC").format(enc="\n".join(cec)))
    return values


def _k3_read(folder: Path) -> dict[tuple[str, str], np.ndarray]:
    """The values of volmap's SINUMERIK files by the K3 rules: (input, output) -> values."""
    out: dict[tuple[str, str], np.ndarray] = {}
    enc = (folder / "AX_EEC.INI").read_text()
    for a, name in zip("XYZ", ("X1", "Y1", "Z1"), strict=True):
        pts = re.findall(rf"^\$AA_ENC_COMP\[0,(\d+),{name}\]=(\S+)$", enc, re.MULTILINE)
        out[(a, a)] = np.array([float(v) for n, v in sorted(pts, key=lambda p: int(p[0]))])
    cec = (folder / "NC_CEC.INI").read_text()
    for t in sorted(set(re.findall(r"^\$AN_CEC_INPUT_AXIS\[(\d+)\]", cec, re.MULTILINE))):
        i = re.search(rf"^\$AN_CEC_INPUT_AXIS\[{t}\]=\((\w+)\)", cec, re.MULTILINE).group(1)
        o = re.search(rf"^\$AN_CEC_OUTPUT_AXIS\[{t}\]=\((\w+)\)", cec, re.MULTILINE).group(1)
        pts = re.findall(rf"^\$AN_CEC\[{t},(\d+)\]=(\S+)$", cec, re.MULTILINE)
        out[(i[0], o[0])] = np.array([float(v) for n, v in sorted(pts, key=lambda p: int(p[0]))])
    return out


def test_sinumerik_baseline_is_the_old_values_plus_the_increments(loop, capsys) -> None:
    root = loop["root"]
    q = {a: loop["full_tables"][a][:, 0] for a in "XYZ"}
    old = _k3_files(root / "k3", q)
    code, _, err = volmap_cap(capsys, "export", loop["recheck"], "--format", "sinumerik",
                              "-o", root / "s_inc", "--increment")
    assert code == 0, err
    code, out, err = volmap_cap(capsys, "export", loop["recheck"], "--format", "sinumerik",
                                "-o", root / "s_new", "--baseline", root / "k3")
    assert code == 0, err
    inc, new = _k3_read(root / "s_inc"), _k3_read(root / "s_new")
    assert set(new) == set(inc) and len(new) == 9
    for key, v in new.items():
        np.testing.assert_allclose(v, inc[key] + old.get(key, 0.0), rtol=0, atol=2.1e-6,
                                   err_msg=str(key))
    assert np.abs(new[("Y", "X")] - inc[("Y", "X")]).max() > 1.5e-3  # the CEC added
    text = (root / "s_new" / "NC_CEC.INI").read_text()
    assert "; EXPORTED WITH --baseline: THE NEW TABLES = THE TABLES ACTIVE DURING" in text
    # the stated residual is the increments' (e - T_new = e_res - dT)
    left = re.compile(r"left by the tables: RMS ([\d.]+) um, max ([\d.]+) um")
    said_new = left.search(out).groups()
    code, out_inc, _ = volmap_cap(capsys, "export", loop["recheck"], "--format", "sinumerik",
                                  "-o", root / "s_inc2", "--increment")
    assert said_new == left.search(out_inc).groups()


def test_mismatched_baselines_are_refused_in_one_line(loop, capsys) -> None:
    root = loop["root"]
    q = {a: loop["full_tables"][a][:, 0] for a in "XYZ"}
    _k3_files(root / "k3_step", q, step_factor=0.5)
    _k3_files(root / "k3_names", q, names=("X1", "Y1", "AX3"))
    bad = root / "old_pitch"
    bad.mkdir()
    (bad / "ini-snippet.ini").write_text((loop["old"] / "ini-snippet.ini").read_text())
    for a in "xyz":
        rows = np.loadtxt(loop["old"] / f"{a}.comp")[::2]
        (bad / f"{a}.comp").write_text("".join(f"{r[0]:.6f} {r[1]:.6f} {r[2]:.6f}\n"
                                               for r in rows))
    s = loop["recheck"]
    cases = [
        (("--format", "sinumerik", "--baseline", root / "k3_step"),
         "--baseline: $AA_ENC_COMP[0,N,X1] of axis X is on 0..750 mm at 50 mm (16 nodes), the "
         "export's on 0..1500 mm at 100 mm (16 nodes): the grids do not match"),
        (("--format", "sinumerik", "--baseline", root / "k3_names"),
         "machine axis AX3 is none of the export's axis_names"),
        (("--format", "linuxcnc", *BACKLASH, "--baseline", bad),
         "[JOINT_0] COMP_FILE of axis X is on 0..1400 mm at 200 mm (8 nodes)"),
        (("--format", "linuxcnc", *BACKLASH, "--baseline", loop["old"], "--increment"),
         "--baseline writes the whole new tables, --increment the increments alone"),
        (("--format", "grid", "--baseline", loop["old"]),
         "--baseline applies to the 1-D table formats"),
        (("--format", "heidenhain", "--baseline", loop["old"]),
         "volmap reads no --format heidenhain table files; give the old map"),
        (("--format", "linuxcnc", *BACKLASH, "--kinematics", "volmapkins", "--baseline",
          loop["old"]), "--baseline with --kinematics volmapkins"),
        (("--format", "linuxcnc", *BACKLASH, "--baseline", root / "nothing"),
         "file not found"),
        (("--format", "linuxcnc", *BACKLASH, "--baseline", loop["recheck"]),
         "the old map was itself measured with the compensation on"),
    ]
    for args, said in cases:
        out = root / "refused"
        code, stdout, err = volmap_cap(capsys, "export", s, "-o", out, *args)
        assert (code, stdout, err.count("\n")) == (2, "", 1), (args, err)
        assert said in err, (said, err)
        assert not out.exists()
    code, _, err = volmap_cap(capsys, "export", loop["full"], "-o", root / "refused",
                              "--format", "linuxcnc", *BACKLASH, "--baseline", loop["old"])
    assert code == 2 and "--baseline applies to a map measured with the controller's " \
        "compensation on" in err and err.count("\n") == 1, err


def test_sinumerik_baseline_conventions_encoders_and_a_pair_in_two_tables(loop, capsys) -> None:
    """What the K3 files mean, read as the control reads them (review 6, BL3-BL5):
    ``cec_holds=correction``: the CEC values are corrections, the new file holds
    old + increment in the same convention; the second encoder's table ($AA_ENC_COMP[1,...])
    is not the export's (encoder 0) and is left alone; two CEC tables of one (input, output)
    pair add up (the control sums every table of an output axis)."""
    root = loop["root"]
    q = {a: loop["full_tables"][a][:, 0] for a in "XYZ"}
    old = _k3_files(root / "k3c", q, cec_pairs=(("Y", "X"), ("Y", "X")))
    enc = root / "k3c" / "AX_EEC.INI"
    step = q["X"][1] - q["X"][0]
    second = [f"$AA_ENC_COMP[1,{n},X1]=0.500000" for n in range(len(q["X"]))]
    second += [f"$AA_ENC_COMP_STEP[1,X1]={step:g}", f"$AA_ENC_COMP_MIN[1,X1]={q['X'][0]:g}",
               f"$AA_ENC_COMP_MAX[1,X1]={q['X'][-1]:g}", "$AA_ENC_COMP_IS_MODULO[1,X1]=0"]
    enc.write_text(enc.read_text().replace("M17", "\n".join(second) + "\nM17"))
    mode = ("--set", "cec_holds=correction")
    code, _, err = volmap_cap(capsys, "export", loop["recheck"], "--format", "sinumerik",
                              "-o", root / "c_inc", "--increment", *mode)
    assert code == 0, err
    code, _, err = volmap_cap(capsys, "export", loop["recheck"], "--format", "sinumerik",
                              "-o", root / "c_new", "--baseline", root / "k3c", *mode)
    assert code == 0, err
    inc, new = _k3_read(root / "c_inc"), _k3_read(root / "c_new")
    assert set(new) == set(inc) and len(new) == 9
    for key, v in new.items():
        # in the files' own terms: the two old tables of (Y, X) summed, the encoder-1 table not
        want = inc[key] + (2.0 * old[key] if key == ("Y", "X") else old.get(key, 0.0))
        np.testing.assert_allclose(v, want, rtol=0, atol=2.1e-6, err_msg=str(key))
