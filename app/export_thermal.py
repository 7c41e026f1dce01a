"""``volmap export --temperature as-measured|20``: which thermal state the tables correct to
(review 2, finding 3).

A map is of the machine at 20 °C (corrected for the scales' expansion, app/errormap/thermal.py)
or of the machine at its temperature during the run (app/machine_state.py). Loaded on a machine
at the temperature it was measured at, tables of the 20 °C machine leave the expansion
α (T − 20) in true length unless the controller's own temperature compensation removes it;
tables of the machine as measured hold it, and are right only at that temperature. The export
writes either:

- ``20``: the machine at 20 °C (ISO 1). A corrected map as it is; a map not corrected, from the
  machine temperature recorded with the readings and the machine file's ``[thermal]``
  expansion coefficient (refused when either is not recorded);
- ``as-measured``: the machine at its temperature during the run. A map not corrected as it
  is; a corrected map with its correction taken back out.

Without the flag the tables are of the map's own basis (what volmap wrote before). The
expansion of axis a moves every measured error by k_a (q_a − q_ref,a) along the axis
(thermal.py eq. 2, k_a = α_a (T_a − 20 °C)): a field of the axes' positioning components
alone, so the map at the other basis is the same map with each positioning component
changed by

    ΔE_aa(q) = s_a · Δk_a · (q − q_ref,a),  s_a = +1 (tool chain), −1 (work chain)         (1)

(a work-chain axis's own errors enter the volumetric error with a minus sign, DESIGN.md),
with Δk = +k to go from 20 °C to as measured and −k the other way. (1) is exact in both
component bases (Legendre: the P1 term; cubic B-splines reproduce a linear function inside
the travel): the coefficients are solved for and the fit checked to 1e-9 of the shift, else
refused. The covariance is the map's: going to as-measured it still holds the correction's
Type B u (the README says so: conservative); going to 20 °C from a map not corrected it has
none of this correction's u (said too). Pure: no I/O.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from app.errors import InputError
from app.machine_state import AXES, Thermal, thermal_note

CHOICES = ("as-measured", "20")
FLAG = "--temperature"


def _basis_word(t: Thermal) -> str | None:
    return {True: "20", False: "as-measured", None: None}[t.corrected]


def temperature_shift(t: Thermal, choice: str | None, expansion, where: str,
                      machine_label: str = "the machine file"
                      ) -> tuple[np.ndarray | None, Thermal, str]:
    """(Δk per axis X, Y, Z to add to the map by (1), or None; the thermal basis of the tables;
    what README.txt and the headers add to the THERMAL BASIS statement) for ``--temperature
    choice`` (None: the map's own basis) of a map whose thermal basis is ``t``.

    Parameters
    ----------
    expansion : procedures.machine.PerAxis or None
        The machine file's ``[thermal]`` expansion coefficient (ppm/K, u), for ``20`` of a map
        not corrected.
    where : str
        The map's file, for the refusals.

    Raises
    ------
    InputError
        ``choice`` not one of :data:`CHOICES`; a map whose thermal basis is not recorded; ``20``
        of a map not corrected whose machine temperature or expansion coefficient is not
        recorded (one line each, nothing written).
    """
    own = _basis_word(t)
    if choice is None:
        return None, t, ""
    if choice not in CHOICES:
        raise InputError(f"{FLAG} {choice}: expected as-measured or 20")
    if own is None:
        raise InputError(f"{FLAG} {choice}: the map does not record its thermal basis (a map "
                         "of an older volmap): make it again with volmap map; nothing "
                         "written", where)
    if choice == own:
        return None, t, (f"{FLAG} {choice}: the map's own basis, as it is")
    if choice == "as-measured":  # a corrected map: its correction taken back out
        k = -np.array([t.correction_ppm[a] for a in AXES]) * 1e-6
        back = Thermal(False, dict(t.temperature_c))
        ppm = ", ".join(f"{a} {t.correction_ppm[a]:+.3g}" for a in AXES)
        return k, back, (f"{FLAG} as-measured: the map's correction to 20 C ({ppm} ppm of the "
                         "positions from the reference) taken back out of the tables; the "
                         "map's U still holds that correction's u, which these tables do not "
                         "carry (U conservative)")
    missing = [what for what, absent in (
        ("the machine temperature is not recorded with the readings (volmap run records it; "
         "an imported table's machine_temperature column)", not t.temperature_c),
        (f"{machine_label} gives no [thermal] expansion_ppm_per_k (the scales' expansion "
         "coefficient)", expansion is None)) if absent]
    if missing:
        raise InputError(f"{FLAG} 20: the map is of the machine at its temperature during the "
                         "run, not corrected to 20 C, and " + "; and ".join(missing)
                         + ": it cannot be corrected to 20 C; nothing written", where)
    alpha = {a: float(expansion.value[i]) for i, a in enumerate(AXES)}
    alpha_u = {a: float(expansion.u[i]) for i, a in enumerate(AXES)}
    correction = {a: -alpha[a] * (t.temperature_c[a] - 20.0) for a in AXES}
    k = np.array([alpha[a] * (t.temperature_c[a] - 20.0) for a in AXES]) * 1e-6
    to20 = Thermal(True, dict(t.temperature_c), None, alpha, alpha_u, correction)
    return -k, to20, (f"{FLAG} 20: corrected to 20 C at the export, from the machine "
                      f"temperature recorded with the readings and {machine_label}'s [thermal] "
                      "expansion coefficient; the map's U holds none of this correction's u "
                      "(u(T) not recorded)")


def export_thermal_note(t: Thermal, fmt: str, statement: str) -> str:
    """The THERMAL BASIS line of the export (app/machine_state.thermal_note) with the
    ``--temperature`` statement of :func:`temperature_shift` appended."""
    note = thermal_note(t, fmt)
    return f"{note}; {statement}" if statement else note


def shifted_map(m, dk: np.ndarray):
    """The ErrorMap ``m`` with each axis's positioning component changed by (1) for Δk (3,):
    the same parameters and covariance, the coefficients of E_aa solved for.

    Raises
    ------
    InputError
        A positioning component whose parameters cannot carry the linear shift (a fixed P1:
        the scale not determined), to 1e-9 of the shift.
    """
    from app.errormap.model import basis

    kin = m.kinematics
    coef = np.array(m.coef, dtype=float)
    for i, a in enumerate(AXES):
        if dk[i] == 0.0:
            continue
        name = f"E{a}{a}"
        idx = [j for j, p in enumerate(m.params) if p.name == name]
        lo, hi = kin.travel[a]
        q = np.linspace(lo, hi, 201)
        target = kin.sign(a) * dk[i] * (q - kin.reference[i])
        if not idx:
            raise InputError(f"{FLAG}: the map has no parameters of {name}, which would carry "
                             "the scales' expansion; nothing written")
        B = np.column_stack([basis(kin, name, m.params[j].order, q) for j in idx])
        delta, *_ = np.linalg.lstsq(B, target, rcond=None)
        if np.max(np.abs(B @ delta - target)) > 1e-9 * max(np.max(np.abs(target)), 1e-300):
            raise InputError(f"{FLAG}: {name}'s parameters (a fixed order: its scale not "
                             "determined) cannot carry the scales' expansion; nothing written")
        coef[idx] += delta
    return dataclasses.replace(m, coef=coef)


__all__ = ["CHOICES", "FLAG", "export_thermal_note", "shifted_map", "temperature_shift"]
