"""volmap run with a manual machine and a manual tracker: the seed-000 way, readings typed in."""

from __future__ import annotations

import math

from click.testing import CliRunner

from app.cli import cli
from app.cli.demo import MACHINE_TOML
from app.session import read_session

PLAN = """
machine = "machine.toml"
[grid]
pattern = "list"
points = [[300.0, 300.0, -300.0], [900.0, 300.0, -300.0], [900.0, 800.0, -500.0],
          [300.0, 800.0, -500.0], [600.0, 550.0, -700.0]]
[[stations]]
id = "S1"
position = [-400.0, -300.0, -1300.0]
[measure]
samples = 1
settle_s = 0.0
"""


def test_typed_readings_go_into_the_session(tmp_path) -> None:
    (tmp_path / "machine.toml").write_text(MACHINE_TOML)
    (tmp_path / "plan.toml").write_text(PLAN)
    session = tmp_path / "s.h5"
    # what the interferometer shows: the range change from the first point, the tracker 40 mm
    # from the plan's rough position (the typed readings must pass the plausibility check)
    points = [(300.0, 300.0, -300.0), (900.0, 300.0, -300.0), (900.0, 800.0, -500.0),
              (300.0, 800.0, -500.0), (600.0, 550.0, -700.0)]
    tracker = (-400.0 + 40.0, -300.0, -1300.0)
    readings = [f"{math.dist(p, tracker) - math.dist(points[0], tracker) + 100.0:.4f}"
                for p in points]
    # place the tracker at S1; the machine temperature (finding 2); mount the reflector
    lines = ["", "20.3", ""]
    lines += [""]  # the tracker's home confirmation
    for k, value in enumerate(readings):
        lines += ["", "abc" if k == 2 else value] + ([value] if k == 2 else [])  # jog; reading
    lines += ["20.5"]  # the machine temperature at the end
    result = CliRunner().invoke(
        cli, ["run", str(tmp_path / "plan.toml"), "--machine", "manual", "--tracker", "manual",
              "--session", str(session), "--operator", "J. Smith"],
        input="\n".join(lines) + "\n")
    assert result.exit_code == 0, result.output
    assert "is not a number" in result.output or "not a number" in result.output.lower()
    obs = read_session(session).observations
    assert [f"{v:.4f}" for v in obs["distance"]] == readings
    assert math.isnan(obs["hz"].iloc[0])
    assert read_session(session).metadata["operator"] == "J. Smith"
    meta = read_session(session).metadata
    assert meta["machine_temperature_mean_c"] == "20.4"
    assert meta["machine_temperature_source"] == "typed by the technician"
