"""``volmap predict`` held against independent truth (issue 16, circular checks).

1. The simulated machine's TRUE error (drivers/sim/machine_model.py) within a limit derived from
   the map's own reported u at each position (not a fixed 3 µm).
2. A hand computation of the Legendre sum f(q) = Σ_k c_k (P_k(u) − P_k(u_ref)),
   u = (2q − lo − hi)/(hi − lo), from model.json parsed with ``json`` (P_1..P_3 written out)
   and DESIGN.md's lever arms, not with the project's model reader.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.stats import chi2, norm

from app.cli import main
from app.errormap.identify import identify
from app.errormap.io import read_model, to_json
from app.errormap.model import FRAME, design
from drivers.sim.machine_model import ErrorModel
from tests.test_errormap import OFFSETS3, kinematics, measured

AT = [(100.0, 200.0, -300.0, 0.0, 0.0, -100.0), (1400.0, 1000.0, -800.0, 100.0, 0.0, -100.0),
      (750.0, 600.0, -500.0, 0.0, 100.0, -100.0)]


def legendre(k: int, u: float) -> float:
    """P_1..P_3 written out."""
    return {1: u, 2: (3 * u * u - 1) / 2, 3: (5 * u**3 - 3 * u) / 2}[k]


def hand_predict(doc: dict, x: float, y: float, z: float, t) -> list[float]:
    """Δp of a bridge CMM (tool chain Y, X, Z) from model.json's Legendre coefficients."""
    kin = doc["kinematics"]
    assert kin["tool_chain"] == ["Y", "X", "Z"] and kin["work_chain"] == []
    assert doc["basis"] == "legendre" and doc["degree"] <= 3
    pos = {"X": x, "Y": y, "Z": z}

    def comp(name: str) -> float:
        axis = name[2]
        lo, hi = kin["travel"][axis]
        u = (2 * pos[axis] - lo - hi) / (hi - lo)
        u_ref = (2 * kin["reference"]["XYZ".index(axis)] - lo - hi) / (hi - lo)
        return sum(p["value"] * (legendre(p["order"], u) - legendre(p["order"], u_ref))
                   for p in doc["parameters"] if p["name"] == name)

    def scalar(name: str) -> float:
        return sum(p["value"] for p in doc["parameters"] if p["name"] == name)

    tx, ty, tz = t
    arms = {"Y": (x + tx, ty, z + tz), "X": (tx, ty, z + tz), "Z": (tx, ty, tz)}
    out = [0.0, 0.0, 0.0]
    for k in "YXZ":
        d = [comp(f"E{e}{k}") for e in "XYZ"]
        a, b, c = (comp(f"E{e}{k}") for e in "ABC")
        r = arms[k]
        rot = (b * r[2] - c * r[1], c * r[0] - a * r[2], a * r[1] - b * r[0])
        out = [out[i] + d[i] + rot[i] for i in range(3)]
    out[0] += -scalar("EC0Y") * y + scalar("EB0Z") * z
    out[1] += -scalar("EA0Z") * z
    return out


def predict(tmp_path: Path, capsys, seed: int) -> tuple[pd.DataFrame, Path]:
    truth = ErrorModel.default()
    p, t, d, cov = measured(truth, OFFSETS3, seed=seed)
    model = tmp_path / f"model{seed}.json"
    model.write_text(json.dumps(to_json(identify(kinematics(truth), p, t, d, cov, 3), "m")))
    at = tmp_path / "at.csv"
    at.write_text("x,y,z,tx,ty,tz\n" + "".join(",".join(f"{v:g}" for v in row) + "\n"
                                               for row in AT))
    with pytest.raises(SystemExit) as info:
        main(["predict", str(model), "--at", str(at)])
    assert info.value.code == 0
    return pd.read_csv(io.StringIO(capsys.readouterr().out), comment="#"), model


# 3 positions × 3 coordinates = 9 z-scores; a two-sided limit at α = 0.001/9 each fails wrongly
# with probability ≤ 0.1 % per seed (Bonferroni): z < 3.87. The map's error minus the truth is
# Gaussian with the reported u when the model holds the truth (degree-3 Legendre holds the
# simulator's polynomials of degree ≤ 3 exactly) and the covariance is right.
Z_LIMIT = float(norm.isf(0.001 / 9 / 2))
SEEDS = (0, 1, 2)
# The lower bound (review 5, other finding 2: |z| < Z_LIMIT alone passes a u 2× too large).
# The 9 errors of one seed are correlated (one model's parameters), so they are whitened with
# their full covariance C = A Σ Aᵀ (A the map's design at the 9 predictions, Σ its parameter
# covariance): χ² = dᵀ C⁻¹ d ~ χ²(9) per seed, the seeds' independent draws add, χ²(27) pooled.
# One-sided at 0.1 %: χ² > χ²₂₇(0.001) = 9.80 fails wrongly with probability 0.1 %; a u 2× too
# large makes χ² 4× smaller (mean 6.75) and fails this bound with probability
# P(χ²₂₇ < 4 × 9.80) = 94 %. Measured: 7.02, 6.99, 7.40 (seeds 0–2, every fit accepted: Σ
# not Birge-scaled), pooled 21.4; with Σ planted 4× (u 2×) 1.75, 1.75, 1.85, pooled 5.35.
CHI2_LOW = float(chi2.ppf(0.001, 9 * len(SEEDS)))


def error_covariance(m, p: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The (3n, 3n) covariance of the modelled error at p (n, 3), tool offsets t (n, 3), mm²:
    the map's parameter covariance through its design (the frame's rigid motion left out, as
    :meth:`ErrorMap.error_u` does, whose squares are its diagonal)."""
    use = [j for j, q in enumerate(m.params) if q.name not in FRAME]
    a = design(m.kinematics, [m.params[j] for j in use], p, t).reshape(3 * len(p), len(use))
    return a @ m.cov[np.ix_(use, use)] @ a.T


def test_predict_is_the_truth_within_the_maps_u(tmp_path, capsys) -> None:
    truth = ErrorModel.default()
    pooled = []
    for seed in SEEDS:
        pred, model = predict(tmp_path, capsys, seed)
        m, _ = read_model(model)
        p = pred[["x", "y", "z"]].to_numpy()
        t = pred[["tx", "ty", "tz"]].to_numpy()
        dp = pred[["dx", "dy", "dz"]].to_numpy()
        true = np.vstack([truth.error(p[i : i + 1], t[i]) for i in range(len(p))])
        u = m.error_u(p, t)
        assert (u > 1e-5).all() and (u < 5e-4).all()  # a real u: 0.01..0.5 µm, not 0 or huge
        z = (dp - true) / u
        assert np.abs(z).max() < Z_LIMIT, (seed, z)
        cov = error_covariance(m, p, t)
        assert np.sqrt(np.diag(cov)) == pytest.approx(u.ravel(), rel=1e-9)
        d = (dp - true).ravel()
        pooled.append(float(d @ np.linalg.solve(cov, d)))
    assert sum(pooled) > CHI2_LOW, pooled


def test_predict_is_the_hand_computed_legendre_sum(tmp_path, capsys) -> None:
    pred, model = predict(tmp_path, capsys, 0)
    doc = json.loads(model.read_text())
    for row in pred.itertuples():
        want = hand_predict(doc, row.x, row.y, row.z, (row.tx, row.ty, row.tz))
        # predict prints 6 decimals (1 nm): 5e-7 mm is its rounding
        assert [row.dx, row.dy, row.dz] == pytest.approx(want, abs=5.1e-7)


MC_DRAWS = 2000


def test_predict_u_is_the_spread_of_repeated_maps(tmp_path, capsys) -> None:
    """ux, uy, uz that ``volmap predict`` prints against the spread of the modelled error over
    MC_DRAWS maps from repeated simulated measurements (tests/helpers_maps.py: new noise and a
    new datum per draw, the same design), at 3 positions × 3 axes.

    (N − 1) s² / u² ~ χ²(N − 1) when u is right; two-sided at α = 0.001 / 9 per quantity, the
    test fails wrongly with probability ≤ 0.1 % (Bonferroni). The printed u is rounded to 1 nm:
    the limits take the interval u ± 0.5 nm."""
    import dataclasses

    from scipy.stats import chi2

    from tests.helpers_maps import Maps

    truth = ErrorModel.default()
    maps = Maps(truth)
    model = tmp_path / "model.json"
    model.write_text(json.dumps(to_json(maps.first, "m")))
    at = tmp_path / "at.csv"
    at.write_text("x,y,z,tx,ty,tz\n" + "".join(",".join(f"{v:g}" for v in row) + "\n"
                                               for row in AT))
    with pytest.raises(SystemExit) as info:
        main(["predict", str(model), "--at", str(at)])
    assert info.value.code == 0
    pred = pd.read_csv(io.StringIO(capsys.readouterr().out), comment="#")
    u = pred[["ux", "uy", "uz"]].to_numpy()
    p, t = np.array(AT)[:, :3], np.array(AT)[:, 3:]
    draws = np.array([dataclasses.replace(maps.first, coef=maps.draw(truth).coef).error(p, t)
                      for _ in range(MC_DRAWS)])  # (N, 3 positions, 3 axes)
    s2 = draws.var(axis=0, ddof=1)
    n = MC_DRAWS - 1
    alpha = 0.001 / 9
    lo, hi = chi2.ppf(alpha / 2, n), chi2.isf(alpha / 2, n)
    assert (u > 2e-5).all()  # a real u, 0.02 µm or more: the rounding is under 2.5 %
    assert (n * s2 / (u + 0.5e-6) ** 2 <= hi).all() and (n * s2 / (u - 0.5e-6) ** 2 >= lo).all(), \
        np.sqrt(s2) / u


def test_predict_refuses_a_map_that_does_not_determine_its_components(tmp_path, capsys
                                                                      ) -> None:
    """Review 3, finding 6: the predicted error rests on every component, so a map that does
    not determine one (model.json ``not_determined``, what export refuses to write) is refused
    in one line, exit 2, nothing written; --allow-undetermined predicts the same numbers and
    the CSV header names the terms."""
    plain, model = predict(tmp_path, capsys, 0)
    doc = json.loads(model.read_text())
    doc["not_determined"] = {"EAZ": "not identified: not separable from EA0Z: fixed to 0"}
    bad = tmp_path / "undetermined.json"
    bad.write_text(json.dumps(doc))
    at, out = tmp_path / "at.csv", tmp_path / "p.csv"
    with pytest.raises(SystemExit) as info:
        main(["predict", str(bad), "--at", str(at), "--out", str(out)])
    err = capsys.readouterr().err
    assert info.value.code == 2 and err.count("\n") == 1 and not out.exists()
    assert "would rest on EAZ, which the error map does not determine" in err
    assert "--allow-undetermined" in err
    with pytest.raises(SystemExit) as info:
        main(["predict", str(bad), "--at", str(at), "--out", str(out), "--allow-undetermined"])
    assert info.value.code == 0
    text = out.read_text()
    assert "# PREDICTED WITH --allow-undetermined: NOT DETERMINED BY THE ERROR MAP, GIVEN " \
           "ANYWAY: EAZ" in text
    allowed = pd.read_csv(io.StringIO(text), comment="#")
    pd.testing.assert_frame_equal(allowed, plain)
