"""``model.evaluate`` (the modelled error without the design matrix) as it was and as it is,
side by side in one process (docs/testing.md, "Suite time", session 10).

The volumetric max's refinement (:func:`app.errormap.volumetric._refine_max`) evaluates a map
at 4 × 343 = 1372 new positions per level, 8 levels per figure; the datum-free figures, the
tables' re-check prediction and every Monte Carlo draw of the rate tests do it again. The old
``evaluate`` summed c · (P_k(u) − P_k(u_ref)) parameter by parameter (a ``legval`` per axis and
order, two array operations per parameter, then each component into the result); the new one
forms each axis's Legendre-Vandermonde matrix once and multiplies it by the coefficients of
that axis's six components (``model._legendre_axis``).

For tests/helpers_maps.py's bridge CMM (degree 3: 51 parameters without the frame's six, as the
volumetric figures evaluate; and degree 4: 69) and two other kinematic chains: CPU µs per call
at 1372 positions (best of ``--repeat`` × 200 calls, one BLAS thread as volmap runs), and the
largest difference of old, new and ``design(...) @ coef`` relative to the largest error.
Usage: ``.venv/bin/python bench/evaluate_vectorized.py``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))


def per_call(f, repeat: int, calls: int = 200) -> float:
    best = float("inf")
    for _ in range(repeat):
        start = time.process_time()
        for _ in range(calls):
            f()
        best = min(best, (time.process_time() - start) / calls)
    return best


def old_evaluate(kin, params, coef, p, t):
    """model.evaluate as it was at session 9's end (main at 31daa66)."""
    from app.errormap.model import AXES, COMPONENTS, FRAME, ROTATION, TRANSLATION, _shared_basis

    n = len(p)
    values: dict[str, np.ndarray] = {}
    bases: dict = {}
    out = np.zeros((n, 3))
    omega = np.zeros(3)
    for c, par in zip(np.asarray(coef, float), params, strict=True):
        if par.name in COMPONENTS:
            f = _shared_basis(kin, par, p, bases)
            v = values.get(par.name)
            values[par.name] = c * f if v is None else v + c * f
        elif par.name == "EC0Y":
            out[:, 0] -= c * p[:, 1]
        elif par.name == "EB0Z":
            out[:, 0] += c * p[:, 2]
        elif par.name == "EA0Z":
            out[:, 1] -= c * p[:, 2]
        elif par.name in FRAME[:3]:
            out[:, FRAME.index(par.name)] += c
        else:
            omega[FRAME.index(par.name) - 3] += c
    arms = kin.lever_arms(p, t) if any(k[:2] in ROTATION for k in values) else {}
    for axis in AXES:
        s = kin.sign(axis)
        for i, e in enumerate(TRANSLATION):
            v = values.get(f"{e}{axis}")
            if v is not None:
                out[:, i] += s * v
        a, b, c = (values.get(f"{e}{axis}") for e in ROTATION)
        if a is None and b is None and c is None:
            continue
        r = arms[axis]
        if a is not None:
            out[:, 1] -= s * a * r[:, 2]
            out[:, 2] += s * a * r[:, 1]
        if b is not None:
            out[:, 0] += s * b * r[:, 2]
            out[:, 2] -= s * b * r[:, 0]
        if c is not None:
            out[:, 0] -= s * c * r[:, 1]
            out[:, 1] += s * c * r[:, 0]
    if omega.any():
        out += np.cross(omega, p + t)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1, user_api="blas")
    from helpers_maps import Maps

    from app.errormap.model import FRAME, Kinematics, design, evaluate, parameters
    from drivers.sim.machine_model import ErrorModel

    maps = Maps(ErrorModel.default())
    rng = np.random.default_rng(1)
    travel, ref = maps.kin.travel, maps.kin.reference
    chains = [maps.kin, Kinematics(("Z",), ("X", "Y"), travel, ref),
              Kinematics(("X", "Z"), ("Y",), travel, (100.0, 200.0, -300.0))]
    p = rng.random((1372, 3)) * [1500.0, 1200.0, -1000.0]
    t = np.broadcast_to(np.array([10.0, 20.0, -100.0]), p.shape)
    for kin in chains:
        for degree in (3, 4):
            params = maps.first.params if degree == 3 else parameters(4)
            coef = (maps.first.coef if degree == 3
                    else 1e-3 * rng.standard_normal(len(params)))
            # the machine's parameters, frame terms out, as the volumetric figures evaluate
            keep = [j for j, q in enumerate(params) if q.name not in FRAME]
            params, coef = [params[j] for j in keep], coef[keep]
            call = (kin, params, coef, p, t)
            a, b, exact = old_evaluate(*call), evaluate(*call), design(*call[:2], p, t) @ coef
            scale = np.abs(exact).max()
            t_old = per_call(lambda call=call: old_evaluate(*call), args.repeat)
            t_new = per_call(lambda call=call: evaluate(*call), args.repeat)
            print(f"tool {''.join(kin.tool_chain):3s} work {''.join(kin.work_chain) or '-':2s} "
                  f"degree {degree} ({len(params)}): old {t_old * 1e6:5.0f} µs, new "
                  f"{t_new * 1e6:5.0f} µs (x{t_old / t_new:3.1f}); |new − old| "
                  f"{np.abs(a - b).max() / scale:.1e}, |new − Aθ| "
                  f"{np.abs(b - exact).max() / scale:.1e}, |old − Aθ| "
                  f"{np.abs(a - exact).max() / scale:.1e}")


if __name__ == "__main__":
    main()
