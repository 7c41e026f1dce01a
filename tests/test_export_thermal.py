"""app/export_thermal.shifted_map against thermal.py eq. 2 written out: the scales' expansion
k moves the volumetric error at a commanded position p by k ⊙ (p − p_ref) whatever the chain
(the scale reads the axis position), tool offset included; the map shifted by Δk must differ
from the map by exactly that, in both component bases and on a machine with a work chain
(whose own errors enter with a minus sign)."""

from __future__ import annotations

import numpy as np
import pytest

from app.errormap.identify import ErrorMap
from app.errormap.model import Kinematics, parameters
from app.errors import InputError
from app.export_thermal import shifted_map

TRAVEL = {"X": (0.0, 1500.0), "Y": (-100.0, 1100.0), "Z": (-1000.0, 0.0)}


def _map(kin: Kinematics, seed: int, degree: int = 3, drop: str = "") -> ErrorMap:
    params = [p for p in parameters(degree, kin=kin) if p.label != drop]
    rng = np.random.default_rng(seed)
    coef = np.array([rng.normal(0, 1e-2 if p.name[1] in "XYZ" else 1e-5) for p in params])
    return ErrorMap(kin, degree, params, coef, np.eye(len(params)) * 1e-12, {},
                    np.zeros((0, 3)), 10.0, 20)


@pytest.mark.parametrize("tool, work, basis", [(("Y", "X", "Z"), (), "legendre"),
                                                (("Z",), ("Y", "X"), "legendre"),
                                                (("Z",), ("Y", "X"), "bspline")])
def test_the_shifted_map_differs_by_the_expansion_field(tool, work, basis) -> None:
    ref = (250.0, 100.0, -300.0)
    kin = Kinematics(tool, work, TRAVEL, ref, basis=basis)
    m = _map(kin, 3)
    dk = np.array([34.5e-6, -11.0e-6, 5.0e-6])
    shifted = shifted_map(m, dk)
    rng = np.random.default_rng(7)
    p = np.column_stack([rng.uniform(*TRAVEL[a], 50) for a in "XYZ"])
    for t in (np.zeros(3), np.array([20.0, -15.0, -150.0])):
        np.testing.assert_allclose(shifted.error(p, t) - m.error(p, t),
                                   dk * (p - np.array(ref)), rtol=0, atol=1e-12)
    assert np.array_equal(shifted.cov, m.cov)
    # squareness and every other component as they were
    for name in ("EYX", "EAZ", "ECY"):
        np.testing.assert_array_equal(shifted.component(name, p[:, 0] * 0 + 500.0)[0],
                                      m.component(name, p[:, 0] * 0 + 500.0)[0])


def test_a_map_whose_scale_is_fixed_cannot_carry_the_expansion() -> None:
    kin = Kinematics(("Y", "X", "Z"), (), TRAVEL, (0.0, 0.0, 0.0))
    m = _map(kin, 4, drop="EXX[P1]")
    with pytest.raises(InputError, match=r"EXX's parameters .* cannot carry the scales' "
                                         r"expansion; nothing written"):
        shifted_map(m, np.array([1e-5, 0.0, 0.0]))
    shifted_map(m, np.array([0.0, 1e-5, 0.0]))  # Y's is free
