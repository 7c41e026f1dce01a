"""``volmap export``: --tables, --extrapolation and --set reach the writers; bad settings are
refused in one line with exit status 2 and nothing written."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.test_export_linuxcnc import model_json, run_cli  # noqa: F401  (the fixture)


def export(model: Path, out: Path, fmt: str, *extra: str, capsys) -> tuple[int, str, str]:
    return run_cli(["export", str(model), "--format", fmt, "-o", str(out), *extra], capsys)


def test_sinumerik_settings_and_summary(model_json: Path, tmp_path: Path,  # noqa: F811
                                        capsys) -> None:
    code, out, err = export(model_json, tmp_path / "s", "sinumerik", "--set",
                            "cec_holds=correction", "--set", "axis_names=X=AX1,Y=AX2,Z=AX3",
                            "--set", "max_points=500", capsys=capsys)
    assert code == 0, err
    eec = (tmp_path / "s" / "AX_EEC.INI").read_text(encoding="ascii")
    cec = (tmp_path / "s" / "NC_CEC.INI").read_text(encoding="ascii")
    assert "$AA_ENC_COMP[0,0,AX1]=" in eec and "$AN_CEC_INPUT_AXIS[0]=(AX1)" in cec
    assert "$AN_CEC holds the correction" in cec
    assert "; tables: least squares" in eec and "nodes: measured" in eec
    assert "lsq cross tables over" in out and "left by the tables: RMS" in out
    assert "axis X nodes: measured" in out


def test_fanuc_settings(model_json: Path, tmp_path: Path, capsys) -> None:  # noqa: F811
    code, _out, err = export(model_json, tmp_path / "f", "fanuc", "--set", "series=30i",
                            "--set", "detection_unit=0.0001", "--set", "max_increment=127",
                            capsys=capsys)
    assert code == 0, err
    text = (tmp_path / "f" / "PARAMETERS.TXT").read_text(encoding="utf-8")
    assert "Series: FANUC Series 30i; detection unit 0.0001 mm" in text
    assert "at most 127 units per point" in text


@pytest.mark.parametrize("fmt, extra, message", [
    ("sinumerik", ["--set", "colour=red"], "--format sinumerik takes no setting 'colour'"),
    ("sinumerik", ["--set", "cec_holds=maybe"], "--set cec_holds=maybe: expected one of"),
    ("sinumerik", ["--set", "max_points=many"], "expected an integer"),
    ("sinumerik", ["--set", "axis_names=Q=AX1"], "expected X=…,Y=…,Z=…"),
    ("sinumerik", ["--set", "nokey"], "expected KEY=VALUE"),
    ("sinumerik", ["--set", "max_points=3"], "exceed MD38000"),
    ("heidenhain", ["--set", "generation=tnc4xx"], "generation tnc4xx: not written"),
    ("isg", ["--tables", "lsq"], "--tables applies to the 1-D tables"),
    ("grid", ["--set", "spacing=nan"], "expected a finite number"),
    ("fanuc", ["--set", "series=31i"], "expected one of 0i, 30i"),
])
def test_refused_settings(model_json: Path, tmp_path: Path, capsys, fmt,  # noqa: F811
                          extra, message) -> None:
    out_dir = tmp_path / "o"
    code, _out, err = export(model_json, out_dir, fmt, *extra, capsys=capsys)
    assert code == 2 and message in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not out_dir.exists() or not any(out_dir.iterdir())


def test_grid_extrapolation_flag(model_json: Path, tmp_path: Path, capsys) -> None:  # noqa: F811
    for mode in ("hold", "model"):
        code, _out, err = export(model_json, tmp_path / mode, "grid", "--extrapolation", mode,
                                capsys=capsys)
        assert code == 0, err
    held = (tmp_path / "hold" / "grid.csv").read_text(encoding="utf-8")
    assert "# beyond_measured: edge value held" in held
    assert held != (tmp_path / "model" / "grid.csv").read_text(encoding="utf-8")


def test_isg_extrapolation_flag(model_json: Path, tmp_path: Path, capsys) -> None:  # noqa: F811
    """Review 2, finding 10: --extrapolation reaches the ISG writer (hold by default, as the
    grid), and the console prints the measured range and the node-status lines the files
    hold, as for the 1-D tables."""
    outs = {}
    for mode in (None, "hold", "model"):
        extra = [] if mode is None else ["--extrapolation", mode]
        code, out, err = export(model_json, tmp_path / str(mode), "isg", *extra, capsys=capsys)
        assert code == 0, err
        outs[mode] = out
    default = (tmp_path / "None" / "volcomp.csv").read_text(encoding="ascii")
    held = (tmp_path / "hold" / "volcomp.csv").read_text(encoding="ascii")
    model = (tmp_path / "model" / "volcomp.csv").read_text(encoding="ascii")
    assert "extrapolation hold (default)" in outs[None]
    strip = [line for line in default.splitlines() if not line.startswith("// volmap:")]
    assert strip == [line for line in held.splitlines() if not line.startswith("// volmap:")]
    assert "// measured range: " in held and "beyond it: each component holds" in held
    assert "beyond it: the model's polynomial extrapolation" in model
    for mode in ("hold", "model"):
        lines = [line.removeprefix("volmap export: ") for line in outs[mode].splitlines()]
        rows = [line.removeprefix("// ") for line in (tmp_path / mode / "volcomp.csv")
                .read_text(encoding="ascii").splitlines()]
        said = [line for line in lines if line.startswith(("measured range:", "axis "))]
        assert len(said) == 4 and all(line in rows for line in said), said
