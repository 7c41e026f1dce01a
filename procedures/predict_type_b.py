"""The Type B terms of the map a plan states, and the noise-free map with them, for the
prediction of ``volmap plan check`` (review 2, finding 6; docs/plan-format.md).

``volmap map`` adds to the map's covariance the Type B terms the plan and machine file state
(app/cli/map_budget.py): the tracker's scale (``[tracker] scale_u_ppm``; app/errormap/scale.py),
the scales' expansion (``[conditions]`` with ``[thermal]``; app/errormap/thermal.py) and the
reflector centring (``[[offsets]] centring_u_um``, in the points' covariance before the fit).
:func:`map_with_type_b` re-solves the noise-free map the same way with the same functions, so
the predicted u is the map's (tests/test_plan.py: 7.400 vs 7.400 µm on the demo's run).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from app.adjustment import Network, SolveOptions, adjust
from procedures.plan import Plan


@dataclass(frozen=True)
class TypeB:
    """The Type B inputs of the map that the plan and its machine file state, as ``volmap map``
    takes them (app/cli/map_budget.py ``Budget``; docs/errormap.md).

    Attributes
    ----------
    scale_u_ppm : float or None
        ``[tracker] scale_u_ppm`` (None: not stated).
    expansion : ScaleExpansion or None
        ``[conditions]`` with the machine file's ``[thermal]`` (None: no temperature stated).
    centring_mm : ndarray of shape (n,) or None
        Every layout point's reflector centring 1σ, mm (None: none stated).
    """

    scale_u_ppm: float | None = None
    expansion: Any = None
    centring_mm: np.ndarray | None = None

    @property
    def any(self) -> bool:
        return bool(self.scale_u_ppm) or self.expansion is not None or \
            self.centring_mm is not None

    def included(self) -> list[str]:
        """The stated terms in words."""
        out = []
        if self.scale_u_ppm:
            out.append(f"tracker scale {self.scale_u_ppm:g} ppm")
        e = self.expansion
        if e is not None:
            t = _per_axis(e.temperature_c, e.temperature_u_c)
            a = _per_axis(e.alpha_ppm_per_k, e.alpha_u_ppm_per_k)
            out.append(f"machine temperature {t} °C with expansion {a} ppm/K")
        if self.centring_mm is not None:
            out.append(f"reflector centring up to {self.centring_mm.max() * 1e3:g} µm")
        return out

    def excluded(self, machine) -> list[str]:
        """What the prediction leaves out because the files do not state it (the map too,
        unless the run records the machine temperature)."""
        out = []
        if self.expansion is None and machine.expansion is None:
            out.append("the machine temperature (the machine file gives no [thermal] "
                       "expansion coefficient: the map is not corrected to 20 °C)")
        elif self.expansion is None:
            out.append("the machine temperature (the plan states no [conditions] "
                       "machine_temperature_c; a temperature the run records enters the map, "
                       "not this prediction: its value is not known before the run)")
        if self.scale_u_ppm is None:
            out.append("the tracker scale (the plan states no [tracker] scale_u_ppm)")
        if self.centring_mm is None:
            out.append("the reflector centring (no [[offsets]] centring_u_um)")
        return out

    def as_dict(self, machine) -> dict[str, Any]:
        return {"included": self.included(), "excluded": self.excluded(machine)}


def _per_axis(value, u) -> str:
    """``23 ± 0.2`` or ``X 23 ± 0.2, Y …`` (one number when the axes agree)."""
    if len(set(value)) == 1 and len(set(u)) == 1:
        return f"{value[0]:g} ± {u[0]:g}"
    return ", ".join(f"{a} {v:g} ± {w:g}" for a, v, w in zip("XYZ", value, u, strict=True))


def stated_type_b(plan: Plan, offsets: np.ndarray | None = None) -> TypeB:
    """The plan's Type B inputs (:class:`TypeB`) for the points with reflector offsets
    ``offsets`` (n, 3) mm (default: the plan's offsets, one each)."""
    from app.errormap.thermal import ScaleExpansion

    expansion = None
    t, a = plan.conditions, plan.machine.expansion
    if t is not None and a is not None:
        expansion = ScaleExpansion(t.value, t.u, t.inputs, a.value, a.u, a.inputs)
    stated = {tuple(np.round(o.t, 3)): o.centring_u_um for o in plan.offsets
              if o.centring_u_um}
    centring = None
    if stated:
        t_all = [o.t for o in plan.offsets] if offsets is None else offsets
        u = np.array([stated.get(tuple(np.round(o, 3)), 0.0)
                      for o in np.asarray(t_all, float).reshape(-1, 3)]) * 1e-3
        centring = u if np.any(u > 0) else None
    return TypeB(plan.tracker.scale_u_ppm, expansion, centring)


def map_with_type_b(method: str, kin, net: Network, commanded: np.ndarray,
                     offset: np.ndarray, degree: int, options: SolveOptions, type_b: TypeB):
    """(the map from the noise alone, the map with ``type_b`` in its covariance) of the
    noise-free network, identified ``method``'s way (docs/errormap.md: the Type B terms of
    ``volmap map``, re-solved the same way)."""
    from app.errormap.direct import identify_direct
    from app.errormap.identify import identify_adjusted
    from app.errormap.scale import scale_sensitivity, with_scale_uncertainty
    from app.errormap.thermal import expansion_shift, with_expansion_u

    results: dict[int, Any] = {}

    def solve(n: Network, k: np.ndarray | None, centring=type_b.centring_mm):
        """The map of network ``n`` with the expansion shift of k, as ``volmap map`` makes
        it."""
        shift = None if k is None else expansion_shift(commanded, k, kin.reference)
        if method == "direct":
            cmd = commanded if shift is None else commanded + shift
            moved = n if shift is None else replace(n, nominal=n.nominal + shift)
            return identify_direct(kin, moved, cmd, offset, degree, options).map
        if id(n) not in results:  # one adjustment per network (the shift moves no reading)
            results[id(n)] = (n, adjust(n, options))
        return identify_adjusted(kin, results[id(n)][1], commanded, offset, degree, shift,
                                 centring)

    noise = solve(net, None, None)
    if not type_b.any:
        return noise, noise
    k0 = None if type_b.expansion is None else type_b.expansion.k()
    m = solve(net, k0) if (k0 is not None or type_b.centring_mm is not None) and \
        method == "two-step" else noise
    if type_b.expansion is not None:
        m = with_expansion_u(m, lambda k: solve(net, k), type_b.expansion)[0]
    if type_b.scale_u_ppm:
        g = scale_sensitivity(lambda n: solve(n, k0), net)
        if g is not None:
            m = with_scale_uncertainty(m, g, type_b.scale_u_ppm * 1e-6)
    return noise, m


__all__ = ["TypeB", "map_with_type_b", "stated_type_b"]
