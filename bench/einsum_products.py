"""The map's weighted products by BLAS against numpy's three-operand ``einsum``, side by side.

Without ``optimize``, ``np.einsum`` with three operands loops over every index of all three in
C without BLAS: ``einsum("nia,nij,njb->ab", X, D, Y)`` (the points' block-diagonal weight,
:meth:`app.errormap.information.PointInformation.quad`) does n·9·k² products in its generic
loop. The same sum as ``(X as 3n × k)ᵀ (D Y as 3n × k)`` is n·9·k products and one BLAS
product of 3n·k² (docs/testing.md, "Suite time", session 10).

One BLAS thread, as ``volmap`` runs (app/cli/group.py; with two on a busy machine OpenBLAS's
spinning threads cost more than the einsum loop).

1. ``PointInformation.quad`` of a real map (a simulated bridge CMM, 5×5×5 grid × 4 offsets, 5
   stations: tests/helpers_maps.py's ``real_chain_map`` geometry), the normal matrix and the
   χ² of the fit: time of each way (best of ``--repeat``) and the largest difference, relative
   to the largest entry.
2. ``datum.RigidFree`` (the datum-free figures' rigid motion of every parameter, eq. 1): GᵀWG
   and GᵀWA over the 8000 quadrature points of tests/helpers_maps.py's map.

3. The volumetric RMS's gradient Σ w e_nᵀ A_n (``volumetric.weighted_gradient``, was
   ``einsum("n,ni,nij->j", w, e, A)``) on the quadrature of the same map's default grid (8000
   points) and of a 100/100/50 mm grid (28 800; tests/test_compare_verdicts.py's PITCH).
   (With two BLAS threads on a busy machine the product was the slower one: 2.6 against
   1.4 ms at 8000 points.)
4. app/errormap/products.py: diag(M C Mᵀ) (``row_variances``, was ``einsum("ij,jk,ik->i")``:
   the assessment's u at the nodes) and A_n C A_nᵀ (``point_covariances``, was
   ``einsum("nij,jk,nlk->nil")``: ``largest_u``) on the same map's node grids (1331 and
   4368 nodes).

Usage: ``.venv/bin/python bench/einsum_products.py [--repeat 20]``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


from timing import best


def old_quad(info, X, Y=None):
    """PointInformation.quad as it was (session 9)."""
    X3 = X if X.ndim == 3 else X[:, :, None]
    Y3 = X3 if Y is None else (Y if Y.ndim == 3 else Y[:, :, None])
    n = len(X3)
    Xf, Yf = X3.reshape(3 * n, -1), Y3.reshape(3 * n, -1)
    out = np.einsum("nia,nij,njb->ab", X3, info.D, Y3) - (info.B.T @ Xf).T @ (info.B.T @ Yf)
    return out if X.ndim == 3 else out[0, 0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=20)
    args = ap.parse_args()
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1, user_api="blas")

    from helpers_maps import OFFSETS4, STATIONS, _geometry, _kin

    from app.adjustment import SolveOptions, adjust
    from app.errormap.information import PointInformation, point_information
    from app.errormap.model import design, parameters
    from app.simulation import _build
    from drivers.sim.machine_model import ErrorModel

    # real_chain_map's network (seed 1): its points' weight and the map's design matrices
    truth = ErrorModel.default()
    rng = np.random.default_rng(1)
    grid, p, t = _geometry()
    actual = np.concatenate([truth.actual(grid, np.array(o)) for o in OFFSETS4])
    sim = _build("bench", {"sigma_offset": 1e-4, "sigma_ppm": 0.15, "relative": True,
                           "noise": 1.0}, [f"P{i:03d}" for i in range(len(p))],
                 np.zeros(len(p), int), p, p + t, actual, STATIONS,
                 rng.uniform(150.0, 450.0, len(STATIONS)), rng)
    result = adjust(sim.network(), SolveOptions(sigma_offset=1e-4, sigma_ppm=0.15))
    info: PointInformation = point_information(result)
    A = design(_kin(truth), parameters(3), p, t)
    r = result.correction
    print(f"points n = {len(p)}, parameters k = {A.shape[2]}, station unknowns "
          f"q = {info.B.shape[1]}")
    for what, f_old, f_new in [
            ("quad(A) (normal matrix)", lambda: old_quad(info, A), lambda: info.quad(A)),
            ("quad(A, d) (right side)", lambda: old_quad(info, A, r[:, :, None]),
             lambda: info.quad(A, r[:, :, None])),
            ("quad(r) (chi2)", lambda: old_quad(info, r), lambda: info.quad(r))]:
        a, b = np.asarray(f_old()), np.asarray(f_new())
        diff = float(np.abs(a - b).max() / np.abs(a).max())
        t_old, t_new = best(f_old, args.repeat), best(f_new, args.repeat)
        print(f"{what:28s} einsum {t_old * 1e3:8.2f} ms  BLAS {t_new * 1e3:8.2f} ms  "
              f"x{t_old / max(t_new, 1e-9):6.1f}  max diff {diff:.1e} of the largest")


    from helpers_maps import Maps

    from app.errormap.datum import RigidFree, _quadrature
    from app.errormap.volumetric import region_axes

    m = Maps(truth).first
    axes = region_axes(m)
    rf = RigidFree(m, axes)
    w = _quadrature(axes)[1]
    G, A = rf._rigid(rf.points), rf.A_quad

    def old_rigid_of():
        N = np.einsum("n,nia,nib->ab", w, G, G)
        return np.linalg.solve(N, np.einsum("n,nia,nij->aj", w, G, A))

    a = old_rigid_of()
    diff = float(np.abs(a - rf.rigid_of).max() / np.abs(a).max())
    t_old, t_new = best(old_rigid_of, args.repeat), best(lambda: RigidFree(m, axes), args.repeat)
    print(f"{'RigidFree (' + str(len(w)) + ' points)':28s} einsum {t_old * 1e3:8.2f} ms  "
          f"whole RigidFree now {t_new * 1e3:6.2f} ms; rigid_of max diff {diff:.1e} of the "
          "largest")

    from app.errormap.volumetric import max_and_rms, weighted_gradient

    use = [j for j, q in enumerate(m.params) if q.name not in ("TX0", "TY0", "TZ0", "RX0",
                                                                "RY0", "RZ0")]
    params = [m.params[j] for j in use]
    for pitch in (None, {"X": 100.0, "Y": 100.0, "Z": 50.0}):
        found = max_and_rms(lambda q: design(m.kinematics, params, q, np.zeros_like(q))
                            @ m.coef[use], region_axes(m, pitch))
        w, e = found["weights"], found["e"]
        Aq = design(m.kinematics, params, found["points"], np.zeros_like(found["points"]))
        a, b = np.einsum("n,ni,nij->j", w, e, Aq), weighted_gradient(w, e, Aq)
        t_old = best(lambda w=w, e=e, Aq=Aq: np.einsum("n,ni,nij->j", w, e, Aq), args.repeat)
        t_new = best(lambda w=w, e=e, Aq=Aq: weighted_gradient(w, e, Aq), args.repeat)
        print(f"{'RMS gradient (' + str(len(w)) + ' points)':28s} einsum {t_old * 1e3:8.2f} ms  "
              f"BLAS {t_new * 1e3:8.2f} ms  x{t_old / max(t_new, 1e-9):6.1f}  max diff "
              f"{float(np.abs(a - b).max() / np.abs(a).max()):.1e} of the largest")

    from app.errormap.products import point_covariances, row_variances
    from app.errormap.volumetric import _machine_design

    C = m.cov[np.ix_(use, use)]
    for pitch in (None, {"X": 100.0, "Y": 100.0, "Z": 50.0}):
        nodes = np.stack(np.meshgrid(*region_axes(m, pitch), indexing="ij"),
                         axis=-1).reshape(-1, 3)
        An = _machine_design(m, nodes)[0]
        M = An.reshape(-1, An.shape[2])
        for what, f_old, f_new in [
                ("row_variances", lambda M=M: np.einsum("ij,jk,ik->i", M, C, M),
                 lambda M=M: row_variances(M, C)),
                ("point_covariances", lambda An=An: np.einsum("nij,jk,nlk->nil", An, C, An),
                 lambda An=An: point_covariances(An, C))]:
            a, b = f_old(), f_new()
            t_old, t_new = best(f_old, args.repeat), best(f_new, args.repeat)
            print(f"{what + ' (' + str(len(nodes)) + ' nodes)':28s} einsum {t_old * 1e3:8.2f} "
                  f"ms  BLAS {t_new * 1e3:8.2f} ms  x{t_old / max(t_new, 1e-9):6.1f}  max diff "
                  f"{float(np.abs(a - b).max() / np.abs(a).max()):.1e} of the largest")

if __name__ == "__main__":
    main()
