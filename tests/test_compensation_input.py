"""app/compensation.compensation_input: what the writers get from an error map (review 7 CM3)."""

from __future__ import annotations

import numpy as np
import pytest

from app.compensation import compensation_input
from app.errormap.identify import ErrorMap
from app.errormap.model import Kinematics, parameters

TRAVEL = {"X": (0.0, 800.0), "Y": (0.0, 600.0), "Z": (-500.0, 0.0)}


def test_the_reference_position_and_sampling_per_axis() -> None:
    """The map's reference position goes to the writers axis by axis (the README's "zero at its
    reference position", LinuxCNC's default home, the reference warnings read it); the
    components are sampled at the pitch from each axis's travel start to its end."""
    kin = Kinematics(("X", "Y", "Z"), (), TRAVEL, (300.0, 200.0, -400.0))
    params = parameters(2, kin=kin)
    n = len(params)
    m = ErrorMap(kin, 2, params, np.zeros(n), np.zeros((n, n)), {}, np.zeros((0, 3)), 10.0, 20)
    inp = compensation_input(m, {"machine": "Mill 7"}, {"X": 100.0, "Y": 50.0, "Z": 250.0})
    assert inp.reference == {"X": 300.0, "Y": 200.0, "Z": -400.0}
    assert inp.machine_name == "Mill 7" and inp.travel == TRAVEL
    for axis, nodes in (("X", np.arange(0.0, 801.0, 100.0)), ("Y", np.arange(0.0, 601.0, 50.0)),
                        ("Z", np.array([-500.0, -250.0, 0.0]))):
        got = inp.components[(inp.components.axis == axis)
                             & (inp.components.component == f"E{axis}{axis}")].position
        assert got.to_numpy() == pytest.approx(nodes, abs=1e-12)


def test_isg_takes_only_its_extrapolation_option(tmp_path) -> None:
    """An API caller passing a 1-D table option to ISG is refused before any file is written
    (the CLI's app/export_settings refuses it earlier, naming the flag)."""
    from app.compensation import write

    kin = Kinematics(("X", "Y", "Z"), (), TRAVEL, (0.0, 0.0, 0.0))
    params = parameters(1, kin=kin)
    n = len(params)
    m = ErrorMap(kin, 1, params, np.zeros(n), np.zeros((n, n)), {}, np.zeros((0, 3)), 10.0, 20)
    inp = compensation_input(m, {}, {"X": 400.0, "Y": 300.0, "Z": 250.0})
    with pytest.raises(ValueError, match=r"--format isg takes no options \['interval', 'tables'\]"):
        write("isg", inp, tmp_path / "out", {"tables": "lsq", "extrapolation": "hold",
                                             "interval": 50})
    assert not (tmp_path / "out").exists()
