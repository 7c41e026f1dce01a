"""What the stated uncertainty u of a map or a point contains, and what it does not.

volmap's u is propagated from the instrument noise the user states (σ = a + b·R, offset + ppm
of the range) through the adjustment and the model fit: a Type B evaluation (GUM 4.3) of the
random part, from the stated σ, not from the scatter of these data; the data enter through the
χ² tests — and, when a test rejects, through the scale factor it applies: σ0² of the network
adjustment or the model fit's Birge ratio squared, both from these data's scatter (Type A,
GUM 4.2). A rejected model fit also adds its lack of fit, a systematic term, to the volumetric
figures. The wording says which of these were applied (review 2, findings 12 and 30), never
"from the stated σ only" when the data scaled u. Systematic effects shared by every reading of
the session are not in it unless the plan states them (the Type B rows); a calibration
certificate must say so (ISO/IEC 17025 7.8.4, GUM 8). One definition, used by ``volmap map``
(``summary.json`` and its CSV comments), ``volmap predict`` and the HTML report.
"""

from __future__ import annotations

import math

NOT_INCLUDED = (
    ("tracker scale", "the tracker's length scale: its calibration and the air's refractive "
     "index (air sensors, e.g. 0.2 K temperature bias = 0.2 ppm = 0.4 µm over 2 m); shared by "
     "every distance of the session, so it does not average out"),
    ("reflector", "reflector centring and offset (the mount's and the reflector's own "
     "errors; the nominal offsets are taken as exact; give [[offsets]] centring_u_um to "
     "include the centring)"),
    ("machine temperature", "machine temperature and thermal drift during the run; no "
     "thermal expansion correction to 20 °C (give the scales' temperature in the plan's "
     "[conditions] and their expansion coefficient in the machine file's [thermal])"),
    ("tracker MPE", "the tracker's maximum permissible error (its specification) and other "
     "Type B contributions"),
)
"""(name, what) of the effects the stated u does not contain."""

STILL_NOT_INCLUDED = (
    ("thermal drift and gradients", "temperature changes during the run and gradients along "
     "the machine: the correction takes every scale at its one stated temperature"),
    ("reflector offset", "the reflector offsets t are taken as exact: an error of a mount's "
     "offset, common to every point measured with it, is not in u"),
)
"""Parts of "machine temperature" and "reflector" that stay out when the rest is included."""


def network_scaling(adjustment: dict | None) -> dict | None:
    """The network adjustment's scaling of u by σ0² (its global χ² test rejected the stated σ).

    Parameters
    ----------
    adjustment : dict or None
        ``sigma0``, ``covariance_scale`` (1 when not scaled), ``dof``; an older summary without
        ``covariance_scale``: scaled when ``chi2_passed`` is False and σ0 > 1.

    Returns
    -------
    dict or None
        ``sigma0`` and ``dof`` (None if not recorded) when u was scaled, else None.
    """
    adj = adjustment or {}
    s0, scale = adj.get("sigma0"), adj.get("covariance_scale")
    if not isinstance(s0, int | float) or not math.isfinite(s0):
        return None
    scaled = (adj.get("chi2_passed") is False and s0 > 1.0) if scale is None else scale != 1.0
    return {"sigma0": float(s0), "dof": adj.get("dof")} if scaled else None


def network_statement(adjustment: dict | None) -> str:
    """What the network's σ0 scaling did to u, for the verdict and the budget ("" if none)."""
    from app.adjustment.statistics import GLOBAL_TEST_ALPHA

    n = network_scaling(adjustment)
    if n is None:
        return ""
    dof = f" (σ0 from these data's scatter, {n['dof']} dof)" if n["dof"] else ""
    return (f"u scaled by σ0 = {n['sigma0']:.3f} (global χ² test rejected at "
            f"{100 * GLOBAL_TEST_ALPHA:g} %: the data scatter more than the stated σ{dof}, or "
            "there are blunders, which a scale factor hides)")


def uncertainty_contents(sigma_offset_mm: float | None, sigma_ppm: float | None,
                         fit: dict | None = None, scale_u_ppm: float | None = None,
                         scale_effect: dict | None = None, terms: dict | None = None,
                         adjustment: dict | None = None) -> dict:
    """The scope of the stated u, as summary.json holds it and the report shows it.

    Parameters
    ----------
    sigma_offset_mm, sigma_ppm : float or None
        The instrument noise used: σ = sigma_offset_mm + sigma_ppm·1e-6·R, mm (None: unknown).
    fit : dict, optional
        The model fit (``chi2``, ``dof``, ``residuals_explained``) if there is a map.
    scale_u_ppm : float, optional
        The tracker's scale standard uncertainty the plan states, ppm.
    scale_effect : dict, optional
        When it was propagated into the map's covariance (app/errormap/scale.py): its
        ``volumetric_u_max_mm``; the scale is then listed as included (Type B).
    terms : dict, optional
        summary.json's ``thermal``, ``centring``, ``tracker_mpe``, ``sample_spread``
        (app/cli/map_budget.py): each moves its row to included, or states its size.
    adjustment : dict, optional
        The network adjustment's ``sigma0``, ``covariance_scale``, ``dof``
        (:func:`network_scaling`): when its global test rejected, u is scaled by σ0².

    Returns
    -------
    dict
        ``included``: list of {name, what}; ``not_included``: list of {name, what};
        ``compared``: stated and compared but not added (the tracker's MPE, the sample
        spread); ``type``: how u was evaluated; ``coverage``: what u is.
    """
    def num(v) -> str:
        return "not recorded" if v is None or not math.isfinite(float(v)) else f"{float(v):g}"

    offset_um = None if sigma_offset_mm is None else sigma_offset_mm * 1e3
    noise = (f"instrument noise as stated: σ = {num(offset_um)} µm + {num(sigma_ppm)} ppm · "
             "range per reading, independent between readings")
    network = network_scaling(adjustment)
    if network:
        noise += f"; in u scaled by σ0 = {network['sigma0']:.3f} (next row)"
    scale = fit.get("covariance_scale") if fit else None
    birge = (math.sqrt(scale) if isinstance(scale, int | float) and math.isfinite(scale)
             and scale > 1.0 else None)
    if birge:
        noise += f"; in u scaled by the model fit's Birge ratio {birge:.3f} (row Birge scaling)"
    included = [{"name": "instrument noise", "what": noise}]
    if network:
        included.append({"name": "network σ0 scaling", "what": network_statement(adjustment)
                         .replace("u scaled", "scaled", 1) + "; Type A (GUM 4.2)"})
    included.append({"name": "adjustment", "what": "the network adjustment (stations, dead "
                     "paths) propagated to the points"})
    from app.errormap.identify import FIT_TEST_ALPHA

    lack_of_fit = False
    if fit:
        what = (f"the error model's least-squares fit, χ² {_chi2(fit.get('chi2'))} / "
                f"{fit.get('dof', '—')} dof")
        if fit.get("residuals_explained") is False:
            what += (": the residuals exceed the stated noise, so the noise as stated "
                     "understates the scatter")
        included.append({"name": "model fit", "what": what})
        if birge:
            included.append({"name": "Birge scaling", "what": (
                f"scaled by the model fit's Birge ratio sqrt(χ²/dof) = {birge:.3f} (its χ² test "
                f"rejected at {100 * FIT_TEST_ALPHA:g} %: from these data's residuals, Type A, "
                "GUM 4.2)" + ("; in the components', squareness' and per-position u only: the "
                              "volumetric max and RMS take the lack of fit (next row) instead, "
                              "on the covariance without this factor, so that the residuals "
                              "count once" if fit.get("residuals_explained") is False
                              and all(isinstance(fit.get(k), int | float) for k in
                                      ("residual_max_mm", "residual_rms_mm")) else ""))})
        if fit.get("residuals_explained") is False:
            r_max, r_rms = fit.get("residual_max_mm"), fit.get("residual_rms_mm")
            known = lack_of_fit = all(isinstance(v, int | float) for v in (r_max, r_rms))
            included.append({"name": "model lack of fit", "what": (
                "Type B (GUM 4.3.7) in the volumetric max and RMS (the verdict's checks, "
                "summary.json's grid_u_*, compare, history, export) only, not in the "
                "per-position u of the CSV files: the error field the model cannot represent, "
                "rectangular within ± the residuals at the measured points "
                f"(max {r_max * 1e3:.2f} µm, RMS {r_rms * 1e3:.2f} µm, / √3), in quadrature "
                "with the covariance part without the Birge factor (the residuals counted "
                "once)" if known else
                "not known (the model.json does not record the residuals): the volumetric "
                "checks are undecided")})
    excluded = [{"name": n, "what": w} for n, w in NOT_INCLUDED]
    if scale_effect is not None and scale_effect.get("propagated"):
        excluded.pop(0)
        largest = float(scale_effect.get("volumetric_u_max_mm", float("nan"))) * 1e3
        included.append({"name": "tracker scale", "what": "Type B (GUM 4.3): the stated "
                         f"standard uncertainty of the tracker's scale, {scale_u_ppm:g} ppm"
                         + (f" (from {scale_effect['source']})" if scale_effect.get("source")
                            else "")
                         + ", propagated into the map's covariance by re-solving the map with the "
                         "distances × (1 + 1 ppm); its share of the volumetric u is at most "
                         f"{largest:.2f} µm in the measured region"})
    elif scale_u_ppm is not None:
        excluded[0] = {"name": "tracker scale", "what": excluded[0]["what"]
                       + f"; the plan states its standard uncertainty as {scale_u_ppm:g} ppm "
                       "(not propagated into u)"}
    type_b = ["the tracker's scale"] if scale_effect is not None and \
        scale_effect.get("propagated") else []
    compared: list[dict] = []
    type_b += _terms(terms or {}, included, excluded, compared)
    random = ("the random component, evaluated from the stated instrument σ (Type B, GUM 4.3)"
              + (f", scaled by the network's σ0 = {network['sigma0']:.3f} from these data's "
                 "scatter (Type A, GUM 4.2: its global χ² test rejected the stated σ)"
                 if network else "")
              + (f", scaled by the model fit's Birge ratio {birge:.3f} (from these data's "
                 "residuals, Type A)" if birge else "")
              + " and checked against the data by the χ² tests")
    if lack_of_fit:
        type_b.append("the model's lack of fit (systematic, in the volumetric max and RMS)")
    kind = (f"{random}; also as Type B (GUM 4.3) " + _and(type_b) if type_b else
            f"{random}: the random part only")
    return {"type": kind,
            "coverage": "u is a standard uncertainty (1σ, k = 1)",
            "included": included, "not_included": excluded, "compared": compared}


def csv_note(fit: dict | None, adjustment: dict | None = None) -> str:
    """What the data did to the per-position u of a CSV file (components.csv, volumetric.csv,
    ``volmap predict``), in ASCII ("" when nothing: u is then the stated σ's propagation and
    the stated Type B terms, :data:`app.cli.map.U_CONTENTS`).

    Parameters
    ----------
    fit : dict or None
        The model fit as summary.json has it (``covariance_scale``, ``residuals_explained``,
        ``residual_max_mm``).
    adjustment : dict or None
        The network adjustment (:func:`network_scaling`).
    """
    said = []
    network = network_scaling(adjustment)
    if network:
        said.append(f"scaled by the network's sigma0 = {network['sigma0']:.3f} (its global chi2 "
                    "test rejected the stated sigma: from these data's scatter, Type A)")
    scale = (fit or {}).get("covariance_scale")
    if isinstance(scale, int | float) and math.isfinite(scale) and scale > 1.0:
        said.append(f"scaled by the model fit's Birge ratio {math.sqrt(scale):.3f} (its chi2 "
                    "test rejected: from these data's residuals, Type A)")
    if (fit or {}).get("residuals_explained") is False:
        r = (fit or {}).get("residual_max_mm")
        size = f" (max residual {r * 1e3:.2f} um / sqrt 3)" if isinstance(r, int | float) else ""
        said.append(f"the model's lack of fit{size} is not in these u: it is in the volumetric "
                    "max and RMS of summary.json")
    return ("u here: " + "; ".join(said)) if said else ""


def _and(names: list[str]) -> str:
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


def _replace(rows: list[dict], name: str, new: list[dict]) -> None:
    """Put ``new`` where the row ``name`` is (or at the end)."""
    at = next((i for i, r in enumerate(rows) if r["name"] == name), len(rows))
    rows[at:at + 1] = new


def _terms(terms: dict, included: list[dict], excluded: list[dict],
           compared: list[dict]) -> list[str]:
    """Move the rows the map's Type B terms cover to ``included`` (with their values), and
    the stated but not added ones (MPE, sample spread) to ``compared``; the names of the Type
    B terms included."""
    still = dict(STILL_NOT_INCLUDED)
    names = []
    thermal = terms.get("thermal") or {}
    if thermal.get("corrected") and thermal.get("propagated"):
        t, a = thermal["temperature_c"], thermal["expansion_ppm_per_k"]
        k, u = thermal["correction_ppm"], thermal["u_ppm"]
        share = float(thermal.get("volumetric_u_max_mm", float("nan"))) * 1e3
        included.append({"name": "machine temperature", "what": (
            "Type B (GUM 4.3): the map is corrected to 20 °C (ISO 1) for the expansion of the "
            "scales, k = α (T − 20 °C) per axis, T " + _xyz(t, "°C") + ", α "
            + _xyz(a, "ppm/K") + ": correction " + _xyz(k, "ppm") + "; u(k) "
            + _xyz(u, "ppm") + " from u²(k) = (T − 20)² u²(α) + α² u²(T) + u²(α) u²(T), "
            "propagated into the map's covariance by re-solving it with each axis' "
            f"commanded coordinates × (1 + 1 ppm); its share of the volumetric u is at most "
            f"{share:.2f} µm in the measured region" + _at_verdict(thermal)
            + _temperature_source(thermal))})
        recorded = (thermal.get("temperature_source") or {}).get("kind") == "recorded"
        _replace(excluded, "machine temperature", [
            {"name": "thermal gradients", "what": GRADIENTS} if recorded else
            {"name": "thermal drift and gradients", "what": still["thermal drift and "
                                                                  "gradients"]}])
        names.append("the scales' thermal expansion")
    elif thermal.get("note"):
        _replace(excluded, "machine temperature", [{"name": "machine temperature", "what": (
            "machine temperature: " + thermal["note"] + "; the map is that of the machine "
            "at its temperature during the run, not at 20 °C")}])
    centring = terms.get("centring") or {}
    if centring.get("propagated"):
        us = sorted({float(e["u_um"]) for e in centring["u_um_by_offset_mm"]})
        included.append({"name": "reflector centring", "what": (
            "Type B: the reflector's centring in its mount, "
            + " / ".join(f"{v:g}" for v in us) + " µm (1σ per coordinate, per point: "
            "[[offsets]] centring_u_um), added to every point's covariance before the map "
            "fit")})
        _replace(excluded, "reflector", [{"name": "reflector offset",
                                          "what": still["reflector offset"]}])
        names.append("the reflector centring")
    elif centring:
        _replace(excluded, "reflector", [{"name": "reflector", "what": (
            "reflector centring and offset: the plan states a centring u, but "
            + centring.get("method", "it was not propagated"))}])
    mpe = terms.get("tracker_mpe")
    if mpe:
        at = (f"; at the longest range {mpe['longest_range_mm'] * 1e-3:.2f} m: MPE "
              f"{mpe['mpe_um_at_longest']:.2f} µm, u = {mpe['u_um_at_longest']:.2f} µm"
              if "longest_range_mm" in mpe else "")
        _replace(excluded, "tracker MPE", [])
        compared.append({"name": "tracker MPE", "what": (
            f"compared, not added: the specification MPE = {mpe['mpe_um']:g} µm + "
            f"{mpe['mpe_ppm']:g} ppm · L, as a standard uncertainty u = MPE/√3 (rectangular, "
            f"GUM 4.3.7){at}. The MPE bounds the tracker's error by its specification: its "
            "random part is the noise already in u (from the stated σ, checked by the χ² "
            "test), its length-scale part is the tracker scale row (the certificate's "
            "measured scale, [tracker] scale_u_ppm); adding the MPE as well would count both "
            "twice. Without a certificate's scale u, u_MPE bounds what the scale could add")})
    spread = terms.get("sample_spread") or {}
    if spread.get("readings_with_spread"):
        s_mean = spread["mean_std_mm"] * 1e3
        share = ("" if "share_of_variance_max" not in spread else
                 f", at most {100 * spread['share_of_variance_max']:.2f} % of the stated σ² "
                 "of any reading")
        compared.append({"name": "sample jitter", "what": (
            f"stated, not added to σ: the samples of a reading scatter by "
            f"{spread['pooled_std_mm'] * 1e3:.3f} µm (pooled over "
            f"{spread['readings_with_spread']} readings), so the mean of "
            f"{spread['samples_min']} or more has s/√n ≤ {s_mean:.3f} µm{share}; the stated σ "
            "is taken as a whole reading's 1σ (the χ² test checks it)")})
    elif spread.get("note"):
        compared.append({"name": "sample jitter", "what": spread["note"] + ": the stated σ is "
                         "taken as a whole reading's 1σ"})
    return names


GRADIENTS = ("temperature gradients along the machine and between the scales and the "
             "thermometer: every scale is taken at the one recorded temperature")
"""What stays out of u when the run recorded the temperature (its drift is in)."""


def _temperature_source(thermal: dict) -> str:
    """Where T came from, for the machine temperature row: the run's readings (their mean,
    span and drift term) or the plan's ``[conditions]``."""
    src = thermal.get("temperature_source") or {}
    if src.get("kind") == "recorded":
        reading = src.get("reading_u_c")
        return (f". T recorded during the run ({src.get('source')}): {src.get('readings')} "
                f"readings, {src['start_c']:.3f} °C at the start, {src['end_c']:.3f} °C at the "
                f"end, mean {src['mean_c']:.3f} °C, span {src['span_k']:.3f} K; u(T)² = "
                f"u_reading² + span²/12 with u_reading {reading:g} K and the drift "
                f"rectangular over the span (GUM 4.3.7): drift term {src['drift_u_k']:.3f} K"
                + (f"; u(T) {math.hypot(reading, src['drift_u_k']):.2g} K"
                   if isinstance(reading, int | float) else ""))
    if src.get("kind") == "plan":
        return ". T from the plan's [conditions], stated before the run (the run recorded none)"
    return ""


def _at_verdict(thermal: dict) -> str:
    """The thermal share in the verdict's volumetric max (its place and direction), beside
    the regional maximum of the share, which may exceed it ("" when not recorded)."""
    at = thermal.get("verdict_max") or {}
    if not all(isinstance(at.get(k), int | float) for k in ("u_thermal_mm", "u_mm")):
        return ""
    where = ", ".join(f"{v:g}" for v in at.get("at_mm") or [])
    return (f"; at the verdict's volumetric max ({where} mm, in the error's direction) "
            f"{at['u_thermal_mm'] * 1e3:.2f} µm of the map's u there, "
            f"{at['u_mm'] * 1e3:.2f} µm")


def _xyz(values: dict, unit: str) -> str:
    v = [values[a] for a in "XYZ"]
    if max(v) - min(v) < 1e-12:
        return f"{v[0]:.4g} {unit}"
    return ", ".join(f"{a} {values[a]:.4g}" for a in "XYZ") + f" {unit}"


def _chi2(value) -> str:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return "—"
    return f"{v:.1f}" if math.isfinite(v) else "—"


__all__ = ["NOT_INCLUDED", "STILL_NOT_INCLUDED", "csv_note", "network_scaling",
           "network_statement", "uncertainty_contents"]
