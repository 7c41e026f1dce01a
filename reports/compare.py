"""Comparison of two error maps of one machine (``volmap compare``) and the history of many
(``volmap history``).

Did the machine change? (:mod:`reports.decision`.) The parameters the two maps share —
components and squareness, without the measurement-frame terms TX0..RZ0 and without what
either map fixed, left out or could not determine — give d = θ_B − θ_A with the combined
covariance C_A + C_B (independent measurements). Two tests, each at α/2 so that an unchanged
machine is called "changed" with probability ≤ α (Bonferroni):

- the global test T = dᵀ C⁺ d ~ χ²(rank C);
- the attribution: every component's (and squareness') own χ² at the Šidák level
  1 − (1 − α/2)^(1/m) over the m components compared; the components it names are "changed".

The machine changed when either test rejects. Did it get worse? That is decided by a test too
(:func:`direction`), never by comparing two point estimates: the volumetric max and the volume
RMS at tool offset 0 in the region both maps measured (the verdict's figures,
:func:`volumetric_with_u`) changed by Δ = B − A with u_comb = sqrt(u_A² + u_B²) (independent
maps); z = Δ / u_comb is N(0, 1) when the figure did not change. With k = z_{1−α/4}:

- "changed: worse" when the max or the RMS grew, z > k: each one-sided test at α/4, so a
  machine whose volumetric error did not change is called worse (exit status 1) with
  probability at most α/2 (Bonferroni; tests/test_compare_rate.py measures each half);
- "changed: improved" when the max or the RMS shrank, z < −k, and neither grew (≤ α/2);
- otherwise "changed (size not significantly different)" when a χ² test rejects, else
  "unchanged".

So an unchanged machine gets a verdict other than "unchanged" with probability at most α (the
χ² tests) + α (the direction tests). Both figures are used because either can move alone: a
squareness change moves the RMS but not a max that lies where the squareness has no lever arm.
Each component (squareness: its magnitude) gets a test on its size, the RMS over the common span
with its u propagated through the component's parameters: "larger" / "smaller" only beyond
z_{1−α/4} u of the size difference, else "size not significantly different" (``worse`` and
``improved`` list the changed components that are significantly larger / smaller; they do not
set the verdict).

Tolerances (the machine file's, µm / µrad) add a second, separate question for the components
that have one: is the change larger than the tolerance? ISO 14253-1 with U = 2·u_comb at the
largest change: "beyond tolerance" (max |d| − U > tolerance), "within tolerance"
(max |d| + U ≤ tolerance), else "undecided".

Exit status of ``volmap compare`` (:func:`exit_status`): 1 when the verdict is "changed: worse"
or a component changed beyond its tolerance without being significantly smaller; 0 otherwise.
"""

from __future__ import annotations

import datetime
import math

import numpy as np

from app.errormap.model import AXES, COMPONENTS, FRAME, SQUARENESS
from reports.data import (
    SAMPLES,
    MapSource,
    ReportError,
    grid_nodes,
    load_map,
    measured_region,
    positions,
    tolerance_for,
    unit_of,
    volumetric_with_u,
)
from reports.decision import ALPHA_DEFAULT, chi_square, iso14253, normal_isf, sidak

DIRECTION_STATISTIC = ("volumetric max in the region both maps measured, tool offset 0 "
                       "(modelled)")
"""What the verdict's "worse" / "improved" is decided on."""


def direction(change: float, u: float, alpha: float) -> tuple[str, float, float]:
    """Sign test of a change with standard uncertainty u at false-alarm rate α/4 per side
    (module docstring: two figures decide the verdict's direction, Bonferroni to α/2).

    Returns (call, z, critical z): "larger" when z = change / u > z_{1−α/4}, "smaller" when
    z < −z_{1−α/4}, else "not significant" (also when u = 0 and there is no change).
    """
    k = normal_isf(alpha / 4.0)
    if u > 0:
        z = change / u
    else:
        z = math.copysign(math.inf, change) if change else 0.0
    call = "larger" if z > k else "smaller" if z < -k else "not significant"
    return call, float(z), k


def _size_with_u(m, name: str, q: np.ndarray) -> tuple[float, float]:
    """RMS of a component over q (mm or rad) and its 1σ, propagated through the component's
    parameters: size = sqrt(mean v²), v = B θ, ∂size/∂θ = Bᵀ v / (n size)."""
    from app.errormap.model import basis

    idx = [j for j, p in enumerate(m.params) if p.name == name]
    if not idx:
        return 0.0, 0.0
    B = np.column_stack([basis(m.kinematics, name, m.params[j].order, q) for j in idx])
    v = B @ m.coef[idx]
    size = float(np.sqrt(np.mean(v**2)))
    if size == 0.0:
        return 0.0, 0.0
    g = B.T @ v / (len(q) * size)
    return size, float(np.sqrt(max(g @ m.cov[np.ix_(idx, idx)] @ g, 0.0)))

BAND_K = 2.0
"""Bands and error bars of the comparison plots: ±2·u_comb."""


def check_compatible(a: MapSource, b: MapSource) -> None:
    """Refuse maps of different machines or with different chains / travel / reference / basis.

    A session must record the machine it measured (a run: its machine file; an import: the
    table's ``# machine:`` line) and its map must have been made with that machine's file; the
    names (and serial numbers, where both state one) of A and B must agree.
    """
    for s in (a, b):
        if s.kind != "session":
            continue
        if not s.recorded_machine:
            raise ReportError(f"{s.path}: the session does not record which machine it measured "
                              "(imported without a '# machine: NAME' line); compare needs "
                              "sessions of one named machine")
        if s.recorded_machine != s.machine:
            raise ReportError(f"{s.path}: the session measured {s.recorded_machine!r} but its "
                              f"error map was made with the machine file of {s.machine!r}")
    if a.machine != b.machine:
        raise ReportError(f"different machines: {a.path} is {a.machine!r}, {b.path} is "
                          f"{b.machine!r}; compare maps of one machine")
    if a.serial and b.serial and a.serial != b.serial:
        raise ReportError(f"different machines: {a.path} has serial {a.serial!r}, {b.path} "
                          f"{b.serial!r}")
    ka, kb = a.model.kinematics, b.model.kinematics
    for what, va, vb in (("tool chain", ka.tool_chain, kb.tool_chain),
                         ("work chain", ka.work_chain, kb.work_chain),
                         ("travel", ka.travel, kb.travel),
                         ("reference position", ka.reference, kb.reference),
                         ("basis", (ka.basis,), (kb.basis,))):
        if _norm(va) != _norm(vb):
            raise ReportError(f"incompatible error maps: {what} {_show(va)} in {a.path} but "
                              f"{_show(vb)} in {b.path}")
    if ka.basis == "bspline" and ka.spans != kb.spans:
        raise ReportError(f"incompatible error maps: {ka.spans} B-spline spans in {a.path} but "
                          f"{kb.spans} in {b.path}")


SHARED_READINGS_LIMIT = 0.01
"""The largest share of the smaller session's readings two maps compared may hold in common
without ``--allow-shared-readings`` (review 3, finding 14). Maps sharing a fraction f of their
readings (one plan) are correlated, Cov(A, B) ≈ f·C, so the difference's variance is about
2(1 − f)·u² where the tests take 2u²: up to 1 % the stated u_comb is at most 0.5 % too large
(1/√(1 − f)) and the false-alarm rates a little conservative; beyond it the tests describe
maps that are not the ones compared."""


def shared_readings(a: MapSource, b: MapSource) -> dict | None:
    """How many readings A and B share (:func:`reports.data.reading_keys`), or None when one
    of them records no readings (a bare model.json): ``shared``, ``readings_a``,
    ``readings_b``, ``fraction`` (of the smaller)."""
    ka, kb = a.reading_keys, b.reading_keys
    if not ka or not kb:
        return None
    n = len(ka & kb)
    return {"shared": n, "readings_a": len(ka), "readings_b": len(kb),
            "fraction": n / min(len(ka), len(kb))}


def shared_text(overlap: dict) -> str:
    """``A and B share 538 of their 540 and 540 readings (99.6 % of the smaller; …)``."""
    return (f"share {overlap['shared']} of their {overlap['readings_a']} and "
            f"{overlap['readings_b']} readings ({overlap['fraction'] * 100:.3g} % of the "
            "smaller; station, segment, point, distance and time equal)")


def check_independent(sources: list[MapSource], same_readings: bool = True,
                      allow_shared: bool = False) -> None:
    """Refuse two of ``sources`` that are one measurement: the same error map — its
    :func:`~app.errormap.memo.fingerprint` (kinematics, parameters, coefficients, covariance,
    bit for bit: a session and its own model.json, a copied file), or every parameter both
    maps estimate equal to the bit (one map written again, or re-made with orders that the
    data fix to zero) — or, with ``same_readings``, two sessions holding the same readings
    (one measurement mapped twice). compare's tests take the maps as independent
    measurements (covariance C_A + C_B); one measurement twice would be called unchanged
    with u_comb = √2·u of nothing (review 2, finding 31). Two sessions sharing more than
    :data:`SHARED_READINGS_LIMIT` of their readings (a session resumed or copied and partly
    measured again) are refused too unless ``allow_shared`` (review 3, finding 14). Two
    independent maps never agree to the bit: their noise differs. history refuses one map
    twice (a duplicate point of its trend); one session's readings mapped two ways are two
    maps there."""
    from app.errormap.memo import fingerprint

    marks = [fingerprint(s.model) for s in sources]
    for j, later in enumerate(sources):
        for i, earlier in enumerate(sources[:j]):
            if marks[i] == marks[j] or _same_values(earlier, later):
                how = (f"fingerprint {marks[j][:12]}" if marks[i] == marks[j] else
                       "every parameter both estimate identical, bit for bit")
                raise ReportError(f"{earlier.path} and {later.path} are the same error map "
                                  f"({how}): a map compared with itself is not two "
                                  "measurements; give maps of different runs")
            if same_readings and later.readings and later.readings == earlier.readings:
                raise ReportError(f"{earlier.path} and {later.path} are maps of the same "
                                  "readings (one measurement mapped twice), not independent "
                                  "measurements as the comparison assumes; give maps of "
                                  "different runs")
            overlap = shared_readings(earlier, later) if same_readings else None
            if (overlap is not None and overlap["fraction"] > SHARED_READINGS_LIMIT
                    and not allow_shared):
                raise ReportError(
                    f"{earlier.path} and {later.path} {shared_text(overlap)}: the comparison "
                    "takes them as independent measurements (u_comb = sqrt(u_A^2 + u_B^2)), "
                    f"which maps sharing more than {SHARED_READINGS_LIMIT:.0%} of their "
                    "readings are not; give maps of different runs, or "
                    "--allow-shared-readings to compare them as if independent")


def _same_values(a: MapSource, b: MapSource) -> bool:
    """Whether every parameter both maps estimate (not fixed in either) has the same value."""
    la, lb = _labels(a.model), _labels(b.model)
    fixed = set(a.model.fixed) | set(b.model.fixed)
    common = [lab for lab in la if lab in lb and lab not in fixed]
    return bool(common) and all(a.model.coef[la[lab]] == b.model.coef[lb[lab]]
                                for lab in common)


def _measured_time(s: MapSource) -> datetime.datetime | None:
    """When the measurement of ``s`` started (:attr:`MapSource.measured_at`), or None."""
    try:
        t = datetime.datetime.fromisoformat(s.measured_at.replace("Z", "+00:00"))
    except ValueError:
        return None
    return t if t.tzinfo is not None else t.replace(tzinfo=datetime.UTC)


def order_note(a: MapSource, b: MapSource, order_as_given: bool) -> str:
    """"" when A was measured before B (or a time is not recorded); else refuse (ReportError),
    or with ``order_as_given`` the sentence saying so: compare takes A as the earlier map,
    and its "worse" / "improved" (and exit status 1) read B against A."""
    ta, tb = _measured_time(a), _measured_time(b)
    if ta is None or tb is None or ta <= tb:
        return ""
    said = (f"A ({a.path}, started {a.measured_at}) was measured after B ({b.path}, started "
            f"{b.measured_at})")
    if not order_as_given:
        raise ReportError(f"{said}: compare takes A as the earlier map, so 'worse' and "
                          "'improved' would be swapped; give them in time order, or "
                          "--order-as-given to compare them as given")
    return said + ": compared as given (--order-as-given), B against A"


def state_entry(s: MapSource) -> dict:
    """``compensation`` and ``thermal`` of a map for compare's and history's ``a`` / ``b`` /
    rows: the state its model.json records (app/machine_state.py; "not recorded" for a map
    of an older volmap), with the thermal ``basis`` and a ``statement``."""
    from app.machine_state import state_of, thermal_text

    state = state_of(s.data, s.path)  # InputError: one line naming the file and the key
    return {"compensation": state.compensation,
            "thermal": {**state.thermal.as_dict(), "basis": state.thermal.basis,
                        "statement": thermal_text(state.thermal)}}


def check_states(a: MapSource, b: MapSource) -> tuple[dict, dict]:
    """The machine states of A and B (:func:`state_entry`); refuse a pair on different thermal
    bases (one corrected to 20 °C, one not: their difference is the scales' expansion, which
    the test would call a change; review 2, finding 4). Compensation on vs off is a
    legitimate before/after comparison: allowed, and stated (:func:`headline`)."""
    ea, eb = state_entry(a), state_entry(b)
    bases = {ea["thermal"]["basis"], eb["thermal"]["basis"]}
    if bases == {"20 C", "as measured"}:
        first, other = (a, b) if ea["thermal"]["basis"] == "20 C" else (b, a)
        raise ReportError(f"different thermal bases: {first.path} is corrected to 20 °C, "
                          f"{other.path} is the machine at its temperature during the run "
                          "(not corrected): their difference is the scales' expansion, not a "
                          "change of the machine; compare maps on one basis (re-map both "
                          "with or without the plan's [conditions])")
    return ea, eb


def state_words(a: dict, b: dict) -> str:
    """The console's statement of the two maps' states (compare's ``a`` / ``b``)."""
    from app.machine_state import compensation_text

    ca, cb = a["compensation"], b["compensation"]
    if ca == cb:
        comp = f"both maps {compensation_text(ca)}"
    else:
        comp = (f"A {compensation_text(ca)}, B {compensation_text(cb)}: a comparison across "
                "a change of the controller's compensation, not of the machine alone")
    ta, tb = a["thermal"], b["thermal"]
    if ta["basis"] == tb["basis"] == "20 C":
        therm = "both corrected to 20 °C"
    elif ta.get("temperature_c") and tb.get("temperature_c"):
        therm = (f"not corrected to 20 °C, machine at {ta['temperature_c']['X']:.2f} °C (A) "
                 f"and {tb['temperature_c']['X']:.2f} °C (B)")
    elif ta["statement"] == tb["statement"]:
        therm = f"both maps: {ta['statement']}"
    else:
        therm = "thermal basis: " + " / ".join(f"{k} {t['statement']}" for k, t in
                                               (("A", ta), ("B", tb)))
    return f"{comp}; {therm}"


def same_temperature_caveat(a: dict, b: dict) -> str:
    """The verdict's caveat where neither map records its machine temperature: the stated
    false-alarm rate assumes both runs at one scale temperature (0.2 K on steel is 2.3 ppm,
    3.1 µm at 1350 mm: a false "worse" on its own)."""
    if any(t["thermal"]["basis"] == "20 C" or t["thermal"].get("temperature_c")
           for t in (a, b)):
        return ""
    return " only if both runs were at the same scale temperature (not recorded)"


def fit_caveat(vol: dict) -> str:
    """The verdict's caveat where a map's model fit was rejected (review 2, finding 11).

    Its volumetric u then holds the lack of fit (:func:`volumetric_with_u`): an unmodelled
    error field of an unchanged machine is either the same in both maps (it cancels in B − A)
    or differs by at most what the residuals bound, so with it in u_comb the worse / improved
    z-tests stay at or below their stated α/4 per side (conservative). The parameters' χ² tests
    carry no such term: they assume the model describes both maps. Not known (an older
    model.json without its residuals): the rates are not guaranteed."""
    said = []
    for key, name in (("lack_of_fit_a", "A"), ("lack_of_fit_b", "B")):
        state = vol.get(key)
        if state == "included":
            said.append(f"{name}'s model fit was rejected: its volumetric u includes the "
                        "model's lack of fit (the worse / improved tests are conservative), "
                        "the chi2 tests assume the model describes both maps")
        elif state == "unknown":
            said.append(f"{name}'s model fit was rejected and its lack of fit is not recorded "
                        "(an older model.json): the stated rates are not guaranteed")
    return "".join(f"; {s}" for s in said)


def check_machine_file(machine, a: MapSource) -> None:
    """Refuse a ``--machine`` file that names another machine than the maps."""
    if machine.name != a.machine:
        raise ReportError(f"--machine names {machine.name!r} but the maps are of {a.machine!r}")


def _norm(v):
    if isinstance(v, dict):
        return {k: tuple(round(float(x), 6) for x in val) for k, val in v.items()}
    return tuple(v) if not v or isinstance(v[0], str) else tuple(round(float(x), 6) for x in v)


def _show(v) -> str:
    if isinstance(v, dict):
        return ", ".join(f"{k} {val[0]:g}..{val[1]:g}" for k, val in v.items())
    return "(" + ", ".join(str(x) for x in v) + ")"


def _tolerances(a: MapSource, b: MapSource, extra: dict | None) -> dict:
    """The tolerances that apply: an explicit machine file's, else A's, else B's."""
    return dict(extra or a.tolerances or b.tolerances or {})


def _labels(m) -> dict[str, int]:
    """Parameter label -> index of the machine parameters (frame terms excluded)."""
    return {p.label: j for j, p in enumerate(m.params) if p.name not in FRAME}


def _left_out(a: MapSource, b: MapSource, skip: dict[str, str]) -> dict[str, str]:
    """Parameters (or whole components) not compared, with the reason."""
    la, lb = _labels(a.model), _labels(b.model)
    out = dict(skip)
    for label in [*la, *(x for x in lb if x not in la),
                  *(x for x in {**a.model.fixed, **b.model.fixed} if x not in la and x not in lb)]:
        name = label.split("[")[0]
        if (label in la and label in lb) or name in skip or name in FRAME:
            continue
        why = [f"fixed in {w}: {m.fixed[label]}" for w, m in (("A", a.model), ("B", b.model))
               if label in m.fixed]
        if len(why) == 2 and a.model.fixed[label] == b.model.fixed[label]:
            why = [f"fixed in A and B: {a.model.fixed[label]}"]
        if not why:
            missing = "B" if label in la else "A"
            other = b.model if label in la else a.model
            why = [f"not in {missing} (degree {other.degree})"]
        out[label] = "; ".join(why)
    return out


def _skipped(a: MapSource, b: MapSource) -> dict[str, str]:
    """Components left out as a whole: not identified or not determined in A or B."""
    out = {}
    for name in (*COMPONENTS, *SQUARENESS):
        where = [w for w, s in (("A", a), ("B", b))
                 if name in s.model.unidentified() or name in s.not_determined]
        if where:
            out[name] = "not determined in " + " and ".join(where)
    return out


def compare_maps(a: MapSource, b: MapSource, *, alpha: float = ALPHA_DEFAULT,
                 tolerances: dict | None = None, order_as_given: bool = False,
                 allow_shared_readings: bool = False) -> dict:
    """The comparison as a JSON-ready dict (see the module docstring).

    Parameters
    ----------
    a, b : MapSource
        The earlier and the later map of one machine.
    alpha : float
        False-alarm rate: P("changed" | the machine did not change) ≤ alpha.
    tolerances : dict, optional
        Machine-file tolerances (µm / µrad); default A's, else B's.
    order_as_given : bool
        Compare A and B as given even when A was measured after B (:func:`order_note`).
    allow_shared_readings : bool
        Compare sessions sharing more than :data:`SHARED_READINGS_LIMIT` of their readings
        (refused otherwise); the result's ``shared_readings`` says what they share.

    Raises
    ------
    ReportError
        Maps of different machines or models (:func:`check_compatible`), thermal bases
        (:func:`check_states`), one measurement twice (:func:`check_independent`), A measured
        after B without ``order_as_given``.
    """
    check_compatible(a, b)
    states = check_states(a, b)
    check_independent([a, b], allow_shared=allow_shared_readings)
    overlap = shared_readings(a, b)
    order = order_note(a, b, order_as_given)
    tol = _tolerances(a, b, tolerances)
    ma, mb = a.model, b.model
    skip = _skipped(a, b)
    la, lb = _labels(ma), _labels(mb)
    common = [lab for lab in la if lab in lb and lab.split("[")[0] not in skip]
    groups = list(dict.fromkeys(lab.split("[")[0] for lab in common))
    ia, ib = [la[lab] for lab in common], [lb[lab] for lab in common]
    d = mb.coef[ib] - ma.coef[ia]
    C = ma.cov[np.ix_(ia, ia)] + mb.cov[np.ix_(ib, ib)]  # independent maps: covariances add
    if not groups:
        raise ReportError(f"nothing to compare: {a.path} and {b.path} share no parameter both "
                          "determine")
    glob = chi_square(d, C)
    level = sidak(alpha / 2.0, len(groups))
    tests = {}
    for name in groups:
        sel = [i for i, lab in enumerate(common) if lab.split("[")[0] == name]
        tests[name] = chi_square(d[sel], C[np.ix_(sel, sel)])
    named = [n for n in groups if tests[n].p_value < level]
    global_rejected = glob.p_value < alpha / 2.0

    components, curves = {}, {}
    span = _common_span(a, b)
    for name in COMPONENTS:
        unit, f = unit_of(name)
        q = np.linspace(*span[name[2]], SAMPLES)
        va, ua = ma.component(name, q)
        vb, ub = mb.component(name, q)
        dq, u = (vb - va) * f, np.hypot(ua, ub) * f  # u_comb = sqrt(uA² + uB²)
        curves[name] = {"q": q, "d": dq, "u": u, "unit": unit}
        at = int(np.argmax(np.abs(dq)))
        usa, usb = _size_with_u(ma, name, q)[1], _size_with_u(mb, name, q)[1]
        entry = {"unit": unit, "max_abs_change": float(np.abs(dq[at])), "at_mm": float(q[at]),
                 "u_comb_at_max": float(u[at]),
                 "range_a": float((va.max() - va.min()) * f),
                 "range_b": float((vb.max() - vb.min()) * f),
                 "size_a": float(np.sqrt(np.mean(va**2)) * f),
                 "size_b": float(np.sqrt(np.mean(vb**2)) * f)}
        entry |= _size_test(entry["size_a"], entry["size_b"], usa * f, usb * f, alpha)
        components[name] = entry | _tested(name, tests, named, tol, entry["max_abs_change"],
                                           entry["u_comb_at_max"], skip)
    squareness = {}
    for name in SQUARENESS:
        (va, ua), (vb, ub) = ma.scalar(name), mb.scalar(name)
        ch, u = (vb - va) * 1e6, math.hypot(ua, ub) * 1e6
        entry = {"unit": "µrad", "a": va * 1e6, "b": vb * 1e6, "change": ch, "u_comb": u,
                 "ratio": abs(ch) / u if u > 0 else None,
                 "size_a": abs(va) * 1e6, "size_b": abs(vb) * 1e6}
        entry |= _size_test(entry["size_a"], entry["size_b"], ua * 1e6, ub * 1e6, alpha)
        squareness[name] = entry | _tested(name, tests, named, tol, abs(ch), u, skip)
    vol = _volumetric(a, b)
    entries = components | squareness
    grew = [n for n in named if entries[n]["size_direction"] == "larger"]
    call, z, k = direction(vol["change_of_max"], vol["u_comb_of_max"], alpha)
    call_rms, z_rms, _ = direction(vol["change_of_rms"], vol["u_comb_of_rms"], alpha)
    if "larger" in (call, call_rms):
        verdict = "changed: worse"
    elif "smaller" in (call, call_rms):
        verdict = "changed: improved"
    elif named or global_rejected:
        verdict = "changed (size not significantly different)"
    else:
        verdict = "unchanged"
    beyond = [n for n, e in entries.items() if e.get("tolerance_decision") == "beyond tolerance"]
    result = {
        "verdict": verdict,
        "changed": named,
        "worse": grew,
        "improved": [n for n in named if entries[n]["size_direction"] == "smaller"],
        "beyond_tolerance": beyond,
        "alpha": alpha,
        "direction": {"statistic": DIRECTION_STATISTIC, "change_um": vol["change_of_max"],
                      "u_comb_um": vol["u_comb_of_max"], "z": z, "critical_z": k,
                      "level_each_side": alpha / 4.0,
                      "call": {"larger": "grew", "smaller": "shrank"}.get(call, call),
                      "rms_change_um": vol["change_of_rms"],
                      "rms_u_comb_um": vol["u_comb_of_rms"], "rms_z": z_rms,
                      "rms_call": {"larger": "grew", "smaller": "shrank"}.get(call_rms,
                                                                               call_rms),
                      "rates": {"worse": alpha / 2.0, "improved": alpha / 2.0,
                                "changed_at_most": min(1.0, 2.0 * alpha)}},
        "global_test": {"statistic": glob.statistic, "dof": glob.dof,
                        "p_value": glob.p_value, "level": alpha / 2.0,
                        "rejected": bool(global_rejected), "parameters": len(common)},
        "attribution": {"components_tested": len(groups), "level_each": level,
                        "rule": "chi2 of each component's parameter differences, Sidak over "
                                "the components at alpha/2"},
        "a": {"path": a.path, "started": a.started, "kind": a.kind, **states[0]},
        "b": {"path": b.path, "started": b.started, "kind": b.kind, **states[1]},
        "order": order,
        "shared_readings": None if overlap is None else {
            **overlap, "statement": f"A and B {shared_text(overlap)}: the tests take them as "
            "independent, so u_comb is overstated by about 1/sqrt(1 - f) and the false-alarm "
            "rates are upper bounds" if overlap["shared"] else ""},
        "machine": a.machine,
        "tolerances": tol,
        "components": components,
        "squareness": squareness,
        "volumetric": vol,
        "not_comparable": [n for n in (*COMPONENTS, *SQUARENESS) if n not in groups],
        "left_out": _left_out(a, b, skip),
        "_curves": curves,
    }
    result["exit_status"] = exit_status(result)
    return result


def _common_span(a: MapSource, b: MapSource) -> dict[str, tuple[float, float]]:
    """Per axis, the part of the travel both maps measured (where their model.json states a
    measured range; outside it a map extrapolates), else the travel."""
    travel = a.model.kinematics.travel
    ra, rb = measured_region(a.model, a.data), measured_region(b.model, b.data)
    span = {}
    for axis in travel:
        lo = max(r[axis][0] for r in (travel, ra or travel, rb or travel))
        hi = min(r[axis][1] for r in (travel, ra or travel, rb or travel))
        span[axis] = (lo, hi) if hi > lo else tuple(travel[axis])
    return span


def _tested(name: str, tests: dict, named: list[str], tol: dict, change: float, u: float,
            skip: dict[str, str]) -> dict:
    """The decision fields of one component or squareness."""
    if name not in tests:
        return {"comparable": False, "note": skip.get(name, "no parameter in common"),
                "chi2": None, "dof": 0, "p_value": None, "changed": False,
                "tolerance": None, "tolerance_key": "", "tolerance_decision": None}
    t, key = tolerance_for(name, tol)
    decision = None
    if t is not None:
        decision = {"conforms": "within tolerance", "does not conform": "beyond tolerance",
                    "undecided": "undecided"}[iso14253(change, u, t)]
    test = tests[name]
    return {"comparable": True, "chi2": test.statistic, "dof": test.dof,
            "p_value": test.p_value, "changed": name in named, "tolerance": t,
            "tolerance_key": key, "tolerance_decision": decision}


def _size_test(size_a: float, size_b: float, u_a: float, u_b: float, alpha: float) -> dict:
    """The size fields of a component or squareness entry: the change of its size, u_comb of
    that change and the direction test (:func:`direction`), display units."""
    change, u = size_b - size_a, math.hypot(u_a, u_b)
    call, z, _ = direction(change, u, alpha)
    return {"u_size_a": u_a, "u_size_b": u_b, "size_change": change, "u_size_change": u,
            "size_z": z, "size_direction": call}


def exit_status(result: dict) -> int:
    """1 when the machine got worse: the verdict "changed: worse" (the volumetric max grew
    significantly), or a component changed beyond its tolerance (ISO 14253-1, U = 2u) without
    being significantly smaller; else 0."""
    if result["verdict"] == "changed: worse":
        return 1
    entries = result["components"] | result["squareness"]
    return int(any(entries[n].get("size_direction") != "smaller"
                   for n in result["beyond_tolerance"]))


def _volumetric(a: MapSource, b: MapSource) -> dict:
    """Volumetric error of A and B at tool offset 0 in the region both measured (edges and
    corners included; :func:`app.errormap.volumetric.volumetric_with_u`, the verdict's
    figure) with their u, the whole grid (extrapolated nodes included) labelled as such, and
    the change, µm."""
    pitch = (a.data.get("kinematics") or {}).get("pitch") or {}
    region = _common_span(a, b)
    va, vb = volumetric_with_u(a.model, pitch, region), volumetric_with_u(b.model, pitch, region)
    nodes = grid_nodes(a.model, pitch)
    ea, eb = a.model.error(nodes), b.model.error(nodes)
    ga, gb = np.linalg.norm(ea, axis=1) * 1e3, np.linalg.norm(eb, axis=1) * 1e3
    inner = np.all([(nodes[:, i] >= region[x][0] - 1e-6) & (nodes[:, i] <= region[x][1] + 1e-6)
                    for i, x in enumerate(AXES)], axis=0)
    vol = {"unit": "µm", "region_mm": {x: list(region[x]) for x in AXES},
           "grid_max_a": va["max_um"], "grid_max_b": vb["max_um"],
           "u_grid_max_a": va["u_max_um"], "u_grid_max_b": vb["u_max_um"],
           "u_comb_of_max": float(np.hypot(va["u_max_um"], vb["u_max_um"])),
           "grid_rms_a": va["rms_um"], "grid_rms_b": vb["rms_um"],
           "u_grid_rms_a": va["u_rms_um"], "u_grid_rms_b": vb["u_rms_um"],
           "u_comb_of_rms": float(np.hypot(va["u_rms_um"], vb["u_rms_um"])),
           "change_of_rms": vb["rms_um"] - va["rms_um"],
           "whole_grid_max_a": float(ga.max()), "whole_grid_max_b": float(gb.max()),
           "change_max": float(np.linalg.norm(eb - ea, axis=1)[inner].max() * 1e3),
           "change_of_max": vb["max_um"] - va["max_um"],
           "lack_of_fit_a": va["lack_of_fit"], "lack_of_fit_b": vb["lack_of_fit"]}
    for key in ("measured_max", "measured_rms"):
        va = (a.summary.get("volumetric_mm") or {}).get(key)
        vb = (b.summary.get("volumetric_mm") or {}).get(key)
        if va is not None and vb is not None:
            vol[f"{key}_a"], vol[f"{key}_b"] = va * 1e3, vb * 1e3
    return vol


def public(result: dict) -> dict:
    """The result without the plotting arrays."""
    return {k: v for k, v in result.items() if not k.startswith("_")}


def compare_paths(path_a, path_b, *, alpha: float = ALPHA_DEFAULT, machine_path=None,
                  order_as_given: bool = False, allow_shared_readings: bool = False) -> dict:
    a, b = load_map(path_a), load_map(path_b)
    tol = None
    if machine_path is not None:
        from procedures.machine import load_machine

        machine = load_machine(machine_path)
        check_machine_file(machine, a)
        tol = machine.tolerances
    return compare_maps(a, b, alpha=alpha, tolerances=tol, order_as_given=order_as_given,
                        allow_shared_readings=allow_shared_readings)


SIZE_WORDS = {"larger": "larger", "smaller": "smaller",
              "not significant": "size not significantly different"}


def signed(z: float, digits: int = 1) -> str:
    """``z`` to ``digits`` decimals, without the minus sign of a value that rounds to zero
    (``-0.0``: review 3, finding 18)."""
    text = f"{z:.{digits}f}"
    return text[1:] if text.startswith("-") and not text.strip("-0.") else text


def headline(result: dict) -> str:
    """One line for QA: the verdict, what changed and how, the test of the direction and the
    false-alarm rates."""
    v = result["verdict"]
    text = v
    entries = result["components"] | result["squareness"]
    if result["changed"]:
        parts = [f"{n} {SIZE_WORDS[entries[n]['size_direction']]}" for n in result["changed"]]
        text += " (" + ", ".join(parts) + ")"
    elif result["global_test"]["rejected"]:
        text += " (spread over the components, none alone beyond its own test)"
    d, vol = result["direction"], result["volumetric"]
    text += (f"; volumetric max {vol['grid_max_a']:.2f} -> {vol['grid_max_b']:.2f} µm "
             f"(z = {signed(d['z'])}), RMS {vol['grid_rms_a']:.2f} -> {vol['grid_rms_b']:.2f} "
             f"µm (z = {signed(d['rms_z'])}); worse / improved beyond ±{d['critical_z']:.2f}")
    a, b = result["a"], result["b"]
    text += (f"; false-alarm rate {result['alpha'] * 100:g} % (changed, chi2 tests), "
             f"{d['rates']['worse'] * 100:g} % (worse)" + same_temperature_caveat(a, b)
             + fit_caveat(vol))
    text += f"; {state_words(a, b)}"
    if result.get("order"):
        text += f"; {result['order']}"
    if (result.get("shared_readings") or {}).get("statement"):
        text += f"; {result['shared_readings']['statement']}"
    if result["beyond_tolerance"]:
        text += "; changed beyond tolerance: " + ", ".join(result["beyond_tolerance"])
    return text


def _badge(verdict: str) -> str:
    from reports.html import esc

    cls = {"unchanged": "pass", "changed: improved": "pass", "changed: worse": "fail",
           "changed (size not significantly different)": "undecided"}[verdict]
    return f'<span class="verdict {cls}">{esc(verdict)}</span>'


def _p(value) -> str:
    return "—" if value is None else f"{value:.2g}"


def compare_html(result: dict) -> str:
    from reports import figures
    from reports.html import esc, figure_html, fmt, page, table

    sig = set(result["changed"])
    k = BAND_K
    a, b = result["a"], result["b"]
    g = result["global_test"]
    att = result["attribution"]
    header = (f"<header><h1>{esc('volmap compare: ' + result['machine'])}</h1>"
              + table(["map", "path", "measured", "kind", "compensation", "thermal basis"],
                      [[k, e["path"], e["started"], e["kind"], e["compensation"],
                        e["thermal"]["statement"]] for k, e in (("A", a), ("B", b))])
              + "<p>Verdict: " + _badge(result["verdict"]) + " " + esc(headline(result))
              + "</p><p>How it is decided: an unchanged machine is called changed with "
              f"probability at most α = {fmt(result['alpha'] * 100, 2)} %. Global test of the "
              f"{g['parameters']} shared parameters: χ² = {fmt(g['statistic'])} on "
              f"{g['dof']} degrees of freedom, p = {_p(g['p_value'])} (changed when p &lt; "
              f"α/2). Each of the {att['components_tested']} components on its own: changed "
              f"when p &lt; {_p(att['level_each'])} (Šidák over the components at α/2). "
              "Worse / improved: the volumetric max or RMS in the region both maps measured "
              "(tool offset 0) grew / shrank by more than "
              f"{fmt(result['direction']['critical_z'], 2)} u_comb (z-tests, false alarm "
              f"at most {fmt(result['direction']['rates']['worse'] * 100, 2)} % each way); an "
              "unchanged machine gets a verdict other than unchanged with probability at most "
              f"{fmt(result['direction']['rates']['changed_at_most'] * 100, 2)} %. "
              "Smaller / larger: the component's RMS over its travel (squareness: its "
              "magnitude) in B against A, by the same test on its propagated u.</p></header>")

    def result_of(e):
        if not e["comparable"]:
            return e["note"]
        if e["changed"]:
            return "CHANGED: " + SIZE_WORDS[e["size_direction"]]
        return "unchanged"

    def tol_of(e):
        if e.get("tolerance") is None:
            return "—", "—"
        return fmt(e["tolerance"]), e["tolerance_decision"]

    rows = []
    for n, e in result["components"].items():
        rows.append([n, e["unit"], fmt(e["max_abs_change"]), fmt(e["at_mm"], 0),
                     fmt(e["u_comb_at_max"]), fmt(e["chi2"]), str(e["dof"]), _p(e["p_value"]),
                     fmt(e["size_a"]), fmt(e["size_b"]), *tol_of(e), result_of(e)])
    comp = table(["component", "unit", "max |B − A|", "at / mm", "u_comb there", "χ²", "dof",
                  "p", "RMS A", "RMS B", "tolerance", "change vs tolerance", "result"], rows,
                 {2, 3, 4, 5, 6, 7, 8, 9, 10})
    sq = result["squareness"]
    sq_rows = [[n, fmt(e["a"]), fmt(e["b"]), fmt(e["change"]), fmt(e["u_comb"]),
                _p(e["p_value"]), *tol_of(e), result_of(e)] for n, e in sq.items()]
    sq_table = table(["squareness", "A / µrad", "B / µrad", "B − A / µrad", "u_comb / µrad",
                      "p", "tolerance / µrad", "change vs tolerance", "result"], sq_rows,
                     {1, 2, 3, 4, 5, 6})
    v = result["volumetric"]
    vol_rows = [["max in the measured region (modelled, tool offset 0; ± u)",
                 f"{fmt(v['grid_max_a'])} ± {fmt(v['u_grid_max_a'])}",
                 f"{fmt(v['grid_max_b'])} ± {fmt(v['u_grid_max_b'])}",
                 f"{fmt(v['change_of_max'])} ± {fmt(v['u_comb_of_max'])}"],
                ["RMS in the measured region (± u)",
                 f"{fmt(v['grid_rms_a'])} ± {fmt(v['u_grid_rms_a'])}",
                 f"{fmt(v['grid_rms_b'])} ± {fmt(v['u_grid_rms_b'])}",
                 f"{fmt(v['change_of_rms'])} ± {fmt(v['u_comb_of_rms'])}"],
                ["max over the whole grid (extrapolated nodes included)",
                 fmt(v["whole_grid_max_a"]), fmt(v["whole_grid_max_b"]),
                 fmt(v["whole_grid_max_b"] - v["whole_grid_max_a"])]]
    if "measured_max_a" in v:
        vol_rows.append(["max at the measured points", fmt(v["measured_max_a"]),
                         fmt(v["measured_max_b"]),
                         fmt(v["measured_max_b"] - v["measured_max_a"])])
    vol = (table(["volumetric error / µm", "A", "B", "B − A"], vol_rows, {1, 2, 3})
           + f"<p>Largest change of the error vector on the grid in the measured region: "
             f"{fmt(v['change_max'])} µm.</p>")
    names = list(sq)
    left = result["left_out"]
    left_html = ("<p>Everything both maps determine was compared.</p>" if not left else
                 "<p class=\"missing\">Left out of the comparison:</p>"
                 + table(["parameter", "why"], [[n, why] for n, why in left.items()]))
    sections = [
        ("components", "Components", comp + figure_html(
            figures.differences(result["_curves"], k, sig))),
        ("squareness", "Squareness", sq_table + figure_html(figures.bars_with_u(
            names, [sq[n]["change"] for n in names], [sq[n]["u_comb"] for n in names], k,
            "µrad", f"Squareness change B − A (error bars ±{k:g}·u_comb)", sig))),
        ("volumetric", "Volumetric error", vol),
        ("left-out", "Not compared", left_html),
    ]
    return page(f"volmap compare: {result['machine']}", header, sections)


# -- history ------------------------------------------------------------------------------------
def history(paths) -> dict:
    """Key figures of every map in time order (one machine)."""
    sources = [load_map(p) for p in paths]
    if not sources:
        raise ReportError("history needs at least one session or model.json")
    machines = {s.machine for s in sources}
    if len(machines) > 1:
        raise ReportError("maps of different machines: " + ", ".join(sorted(repr(m) for m in
                                                                            machines)))
    for s in sources[1:]:
        check_compatible(sources[0], s)
    check_independent(sources, same_readings=False)  # one map twice: a duplicate point
    sources.sort(key=lambda s: s.started)
    tol = next((s.tolerances for s in reversed(sources) if s.tolerances), {})
    rows = []
    for s in sources:
        m = s.model
        vol = s.summary.get("volumetric_mm") or {}
        region = measured_region(m, s.data)
        region_vol = volumetric_with_u(m, (s.data.get("kinematics") or {}).get("pitch") or {},
                                       region)
        gmax, grms = region_vol["max_um"], region_vol["rms_um"]
        mmax = vol["measured_max"] * 1e3 if vol.get("measured_max") is not None else None
        mrms = vol["measured_rms"] * 1e3 if vol.get("measured_rms") is not None else None
        row = {"path": s.path, "started": s.started, "kind": s.kind, **state_entry(s),
               "volumetric_max_um": gmax, "volumetric_rms_um": grms,
               "volumetric_u_max_um": region_vol["u_max_um"],
               "volumetric_u_rms_um": region_vol["u_rms_um"],
               # u holds a rejected fit's lack of fit: "included" (finding 11)
               "volumetric_lack_of_fit": region_vol["lack_of_fit"],
               "measured_max_um": mmax, "measured_rms_um": mrms,
               "squareness_urad": {n: m.scalar(n)[0] * 1e6 for n in SQUARENESS},
               "squareness_u_urad": {n: m.scalar(n)[1] * 1e6 for n in SQUARENESS},
               "range": {}}
        for name in COMPONENTS:
            q = positions(m, name[2], region=region)
            v, _ = m.component(name, q)
            row["range"][name] = float((v.max() - v.min()) * unit_of(name)[1])
        rows.append(row)
    return {"machine": sources[0].machine, "tolerances": tol, "maps": rows}


def history_html(h: dict) -> str:
    from reports import figures
    from reports.html import esc, figure_html, fmt, page, table

    rows = h["maps"]
    tol = h["tolerances"]
    times = [r["started"] for r in rows]
    labels = [r["path"] for r in rows]

    def tol_of(key):
        v = tol.get(key)
        return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else None

    vol = {"max (measured region, tool offset 0)": ([r["volumetric_max_um"] for r in rows],
                                                    [r["volumetric_u_max_um"] for r in rows]),
           "RMS (measured region, tool offset 0)": ([r["volumetric_rms_um"] for r in rows],
                                                    [r["volumetric_u_rms_um"] for r in rows]),
           "max (measured points)": ([r["measured_max_um"] for r in rows], None),
           "RMS (measured points)": ([r["measured_rms_um"] for r in rows], None)}
    figs = [figures.trend(times, {n: {"y": y, "u": u, "text": labels}
                                  for n, (y, u) in vol.items()
                                  if any(v is not None for v in y)},
                          "Volumetric error (µm; the measured region's at tool offset 0 with "
                          "error bars ±2u)", "µm", tol_of("volumetric_max_um"))]
    sq_tol = [tolerance_for(n, tol)[0] for n in SQUARENESS]
    figs.append(figures.trend(times, {n: {"y": [r["squareness_urad"][n] for r in rows],
                                          "u": [r["squareness_u_urad"][n] for r in rows],
                                          "text": labels} for n in SQUARENESS},
                              "Squareness (µrad, error bars ±2u)", "µrad",
                              sq_tol[0] if len(set(sq_tol)) == 1 else None, symmetric=True))
    lin = [n for n in COMPONENTS if unit_of(n)[0] == "µm"]
    ang = [n for n in COMPONENTS if unit_of(n)[0] == "µrad"]
    for names, unit, title in ((lin, "µm", "Range of each translational component over the "
                                "measured part of the travel (µm)"),
                               (ang, "µrad", "Range of each angular component over the "
                                "measured part of the travel (µrad)")):
        t = {tolerance_for(n, tol)[0] for n in names}
        figs.append(figures.trend(times, {n: {"y": [r["range"][n] for r in rows],
                                              "text": labels} for n in names}, title, unit,
                                  t.pop() if len(t) == 1 else None))
    table_rows = [[r["started"], r["path"], r["compensation"], r["thermal"]["statement"],
                   fmt(r["volumetric_max_um"]),
                   fmt(2 * r["volumetric_u_max_um"]),
                   fmt(r["volumetric_rms_um"]), fmt(r["measured_max_um"]),
                   fmt(r["measured_rms_um"]),
                   *(fmt(r["squareness_urad"][n]) for n in SQUARENESS)] for r in rows]
    body = table(["measured", "map", "compensation", "thermal basis",
                  "max in the measured region / µm", "its U = 2u / µm",
                  "RMS in the measured region / µm",
                  "measured points max / µm", "measured points RMS / µm",
                  *(f"{n} / µrad" for n in SQUARENESS)], table_rows,
                 {4, 5, 6, 7, 8, 9, 10, 11})
    tol_rows = [[k, str(v)] for k, v in tol.items()]
    header = (f"<header><h1>{esc('volmap history: ' + h['machine'])}</h1>"
              f"<p>{len(rows)} error maps, {esc(times[0])} … {esc(times[-1])}.</p></header>")
    sections = [("maps", "Maps", body + (table(["tolerance", "value"], tol_rows)
                                         if tol_rows else "<p>No tolerances stated.</p>")),
                ("trends", "Trends", "".join(figure_html(f) for f in figs))]
    return page(f"volmap history: {h['machine']}", header, sections)
