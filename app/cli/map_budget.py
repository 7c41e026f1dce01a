"""The Type B inputs of ``volmap map``, from the session's record, its plan and the machine file.

- the tracker's scale u: the session's record, else the plan (app/tracker_record.py), re-solved
  into the map by app/cli/map.py (app/errormap/scale.py), and the calibration certificate
  behind it (app/tracker_calibration.py: without a valid one no length check is proven);

- the scales' thermal expansion: ``[thermal]`` of the machine file and ``[conditions]`` of the
  plan; the map is corrected to 20 °C and the correction's u is propagated
  (app/errormap/thermal.py, re-solved like the tracker's scale, app/errormap/scale.py);
- the reflector's centring in its mount (``[[offsets]] centring_u_um``): a position error of
  every point's reflector, added to the points' covariance before the fit
  (app/errormap/information.py ``with_point_variance``; docs/errormap.md, "Reflector
  centring");
- the tracker's MPE (``[tracker] mpe_um``, ``mpe_ppm``): stated with its standard uncertainty
  (rectangular, GUM 4.3.7) and compared, not added (app/uncertainty_scope.py says why);
- the readings' sample spread (the journal's ``std`` of ``samples`` samples): its pooled
  value and its largest share of a reading's variance, stated (not added: docs/errormap.md).
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
from pathlib import Path

import numpy as np

from app.errormap.thermal import ScaleExpansion, expansion_shift
from app.errors import InputError
from app.tracker_calibration import Calibration, calibration
from app.tracker_record import ScaleU, scale_u


@dataclasses.dataclass(frozen=True)
class Budget:
    """What the plan and machine file state beyond the instrument noise.

    Attributes
    ----------
    expansion : ScaleExpansion or None
        The scales' temperatures and expansion coefficients (None: not both stated).
    expansion_note : str
        Why there is no correction when only one of the two files states its part.
    temperature_source : dict
        Where the scales' temperature came from (summary.json ``thermal.temperature_source``):
        ``kind`` "recorded" (the run's readings: mean, span, the drift term) or "plan" (the
        plan's ``[conditions]``, stated before the run), and what it says.
    centring_um : dict of (float, float, float) to float
        Reflector offset t (mm, rounded to 1 µm) -> centring 1σ, µm per coordinate.
    mpe_um, mpe_ppm : float or None
        The tracker's MPE = mpe_um + mpe_ppm · L.
    warnings : tuple of str
        The map's warnings about the recorded machine temperature (app/temperature_doubt.py):
        doubtful beside the air or the plan, a single reading.
    doubtful : tuple of str
        The length checks' U gaps of a doubtful machine temperature (summary.json
        ``thermal.doubtful``, reports/decision.py ``u_gaps``).
    scale : ScaleU
        The tracker's stated scale u and where it came from: the session's record, else the
        plan (app/tracker_record.py; review 3, finding 10).
    calibration : Calibration
        The tracker's calibration certificate and whether the run lies in its period
        (summary.json ``tracker_calibration``, app/tracker_calibration.py; review 3, 8).
    """

    expansion: ScaleExpansion | None = None
    expansion_note: str = ""
    temperature_source: dict = dataclasses.field(default_factory=dict)
    centring_um: dict = dataclasses.field(default_factory=dict)
    mpe_um: float | None = None
    mpe_ppm: float | None = None
    warnings: tuple[str, ...] = ()
    doubtful: tuple[str, ...] = ()
    scale: ScaleU = dataclasses.field(default_factory=lambda: ScaleU(None))
    calibration: Calibration = dataclasses.field(default_factory=lambda: calibration({}, ""))

    def shift(self, commanded: np.ndarray, kin, k: np.ndarray | None = None
              ) -> np.ndarray | None:
        """The expansion's share of every point's measured error, (n, 3) mm (thermal.py eq.
        2), at the stated k or at ``k``; None without a stated expansion."""
        if self.expansion is None:
            return None
        return expansion_shift(commanded, self.expansion.k() if k is None else k,
                               kin.reference)

    def recorded_mean(self) -> dict[str, float] | None:
        """The mean machine temperature the run recorded, per axis (°C), or None."""
        src = self.temperature_source
        if src.get("kind") != "recorded":
            return None
        return {a: float(src["mean_c"]) for a in ("X", "Y", "Z")}

    def centring_mm(self, offsets: np.ndarray, direct) -> np.ndarray | None:
        """Every point's centring 1σ, mm (None when none is stated, or with --direct: the
        direct map has no point stage to add it to)."""
        if not self.centring_um or direct is not None:
            return None
        keys = [tuple(np.round(o, 3).tolist()) for o in np.asarray(offsets, float)]
        u = np.array([self.centring_um.get(k, 0.0) for k in keys]) * 1e-3
        return u if np.any(u > 0) else None

    def summary(self, m, thermal_g, region: np.ndarray, t_vol, table, centring_used: bool,
                result=None, direct: bool = False) -> dict:
        """summary.json's ``thermal``, ``centring``, ``tracker_mpe``, ``sample_spread`` and
        ``tracker_calibration`` (``result``: the adjustment, for its ranges and a-priori σ)."""
        out: dict = {"tracker_calibration": self.calibration.as_dict()}
        if self.expansion is not None:
            thermal = self.expansion.as_dict()
            thermal["temperature_source"] = dict(self.temperature_source)
            thermal["propagated"] = thermal_g is not None
            if self.doubtful:
                thermal["doubtful"] = list(self.doubtful)
            thermal["method"] = ("measured errors corrected by -k_a (q_a - q_ref,a) per axis "
                                 "before the fit (app/errormap/thermal.py eq. 2); C_B = G "
                                 "cov(k) G^T with G from re-solving the map with each axis' "
                                 "commanded coordinates x (1 + 1 ppm)")
            if thermal_g is not None:
                added = thermal_g @ self.expansion.cov_k() @ thermal_g.T
                u = np.linalg.norm(dataclasses.replace(m, cov=added).error_u(region, t_vol),
                                   axis=1)
                thermal["volumetric_u_max_mm"] = float(u.max())
            out["thermal"] = thermal
        elif self.expansion_note:
            out["thermal"] = {"corrected": False, "note": self.expansion_note,
                              **({"temperature_source": dict(self.temperature_source)}
                                 if self.temperature_source else {}),
                              **({"doubtful": list(self.doubtful)} if self.doubtful else {})}
        if self.centring_um:
            out["centring"] = {"u_um_by_offset_mm": [
                {"t": list(k), "u_um": v} for k, v in self.centring_um.items()],
                "propagated": centring_used,
                "method": "u^2 I added to every point's 3x3 covariance (and to the points' "
                          "full weight) before the map fit" if centring_used else
                          "not propagated: the direct map (--direct) has no point stage"
                          if direct else "not propagated: no point has an offset the plan "
                          "states a centring for"}
        if self.mpe_um is not None or self.mpe_ppm is not None:
            out["tracker_mpe"] = mpe_statement(self.mpe_um or 0.0, self.mpe_ppm or 0.0,
                                               _longest_range_mm(result))
        spread = sample_spread(table)
        if spread is not None:
            sigma = _smallest_sigma_mm(result)
            if spread.get("readings_with_spread") and sigma is not None:
                spread["smallest_sigma_mm"] = sigma
                spread["share_of_variance_max"] = (spread["mean_std_mm"] / sigma) ** 2
            out["sample_spread"] = spread
        return out

    @classmethod
    def of(cls, plan_text: str, machine, where: str, metadata=None, frame=None) -> Budget:
        """The budget a session's plan text, the machine file and the session's ``metadata``
        (the machine temperatures its run recorded: app/machine_state.py) state; the recorded
        machine temperature held against the air of the readings ``frame`` (its
        ``temperature`` column) and the plan's ``[conditions]`` (app/temperature_doubt.py)."""
        from app.machine_state import session_temperature

        # one record of the machine temperature for the correction, U, verdict, machine state
        # and exports: the run's readings, else an imported table's column (review 3, 9)
        recorded, disagree = session_temperature(metadata or {}, frame)
        try:  # the session's record of the tracker scale u, else its plan's (finding 10)
            scale = scale_u(metadata or {}, plan_text)
        except ValueError as exc:
            raise InputError(str(exc), where) from None
        certificate = calibration(metadata or {}, plan_text)  # finding 8
        if certificate.status == "malformed":  # an imported '# tracker_calibrated: …' line
            raise InputError(certificate.gap, where)
        if not plan_text and recorded is None:
            return cls(warnings=tuple(w for w in (scale.warning, certificate.warning) if w),
                       scale=scale, calibration=certificate)
        from procedures.machine import TomlDoc
        from procedures.plan import read_conditions_table

        conditions, thermometer_u, centring, mpe = None, None, {}, (None, None)
        with tempfile.TemporaryDirectory() as folder:
            path = Path(folder) / "plan.toml"
            path.write_text(plan_text, encoding="utf-8")
            try:
                root = TomlDoc(path, "plan").root()
                conditions, thermometer_u = read_conditions_table(root)
                for e in root.tables("offsets"):
                    u = e.number("centring_u_um", None, minimum=0.0)
                    if u is not None:
                        centring[tuple(round(float(v), 3) for v in e.numbers("t", 3))] = u
                tracker = root.table("tracker", required=False)
                mpe = ((tracker.number("mpe_um", None, minimum=0.0),
                        tracker.number("mpe_ppm", None, minimum=0.0))
                       if tracker is not None else (None, None))
            except InputError as exc:
                raise InputError(f"the session's plan: {exc.message}", where) from None
        temperature, source, why = _scale_temperature(recorded, conditions, thermometer_u)
        expansion, note = None, why
        if temperature is not None and machine.expansion is not None:
            t, a = temperature, machine.expansion
            expansion = ScaleExpansion(t.value, t.u, t.inputs, a.value, a.u, a.inputs)
        elif temperature is not None:
            note = (f"the {'run recorded' if source['kind'] == 'recorded' else 'plan states'} "
                    "the machine temperature but the machine file gives no [thermal] "
                    "expansion_ppm_per_k: not corrected")
        warnings, doubtful = _checked(recorded, source, conditions, thermometer_u, frame,
                                      expansion, note)
        warnings = tuple(w for w in (disagree, scale.warning, certificate.warning) if w) \
            + warnings
        return cls(expansion, note, source, centring, *mpe, warnings, doubtful, scale,
                   certificate)


def _checked(recorded, source: dict, conditions, thermometer_u: float | None, frame,
             expansion, note: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(warnings, U gaps) of the recorded machine temperature: doubtful beside the air of the
    readings or the plan's ``[conditions]``, one reading only (app/temperature_doubt.py). The
    map keeps the correction with the value as recorded and says so."""
    from app.temperature_doubt import air_mean_c, doubts, single_reading

    if recorded is None:
        return (), ()
    if expansion is not None:
        action = (f"the map is corrected with it as recorded "
                  f"({expansion.as_dict()['correction_ppm']['X']:+.1f} ppm)")
    else:
        action = "the map is not corrected with it (" + (note or "no expansion stated") + ")"
    where = (f"{recorded.source or 'source not recorded'}, {recorded.readings} reading"
             f"{'' if recorded.readings == 1 else 's'} in the session's machine temperature "
             "record")
    found = doubts(recorded.mean_c, where, air_mean_c(frame),
                   recorded.u_mean_k(thermometer_u), conditions, action)
    one = single_reading(recorded.readings)
    if one is not None:
        source["drift"] = "not observed: one reading (no drift term in u(T))"
    return (tuple(d.warning for d in found) + ((one,) if one else ()),
            tuple(d.gap for d in found))


def _scale_temperature(recorded, conditions, thermometer_u: float | None):
    """(the scales' temperature as a PerAxis, its source for summary.json, why there is
    none): the run's recorded readings first (their mean, u² = u_reading² + span²/12, the
    drift rectangular over the span: GUM 4.3.7), else the plan's ``[conditions]``."""
    from procedures.machine import PerAxis

    if recorded is not None:
        u = recorded.u_mean_k(thermometer_u)
        source = {"kind": "recorded", "source": recorded.source, "readings": recorded.readings,
                  "start_c": recorded.start_c, "end_c": recorded.end_c,
                  "mean_c": recorded.mean_c, "span_k": recorded.span_k,
                  "reading_u_c": recorded.u_c if recorded.u_c is not None else thermometer_u,
                  "drift_u_k": recorded.drift_u_k,
                  "drift": "rectangular over the span of the readings (max - min): u = span / "
                           "sqrt(12) (GUM 4.3.7)",
                  "plan_conditions_used": False}
        if u is None:
            typed = ("the run recorded the machine temperature as typed by the technician"
                     if not recorded.source.startswith("the table's") else
                     f"the machine temperature is recorded ({recorded.source}) with no u of "
                     "its own (no '# machine_temperature_u_c:' line)")
            return None, source, (f"{typed}, but the plan states no [conditions] "
                                  "thermometer_u_c for the thermometer: its u is unknown, not "
                                  "corrected")
        return PerAxis((recorded.mean_c,) * 3, (u,) * 3, (0, 0, 0)), source, ""
    if conditions is not None:
        return conditions, {"kind": "plan", "source": "the plan's [conditions] (stated before "
                            "the run; the run recorded none)"}, ""
    return None, {}, ""


def with_thermal(m, solve_k, expansion: ScaleExpansion, options):
    """(map with the scales' expansion Type B covariance added, G = ∂θ/∂k (P, 3)), or (m,
    None) when a re-solved map differs in its parameters. ``solve_k(k, plain)``: the map with
    the expansion shift of k (3,) and the options ``plain`` (--reject off)
    (:func:`app.errormap.thermal.with_expansion_u`)."""
    from app.errormap.thermal import with_expansion_u

    plain = dataclasses.replace(options, reject=False)
    return with_expansion_u(m, lambda k: solve_k(k, plain), expansion)


SQRT3 = math.sqrt(3.0)


def mpe_statement(mpe_um: float, mpe_ppm: float, longest_mm: float | None) -> dict:
    """The MPE as stated, its standard uncertainty (rectangular over ±MPE: u = MPE/√3, GUM
    4.3.7) at the longest range of the session, and that it is compared, not added."""
    out = {"mpe_um": mpe_um, "mpe_ppm": mpe_ppm, "included": False,
           "distribution": "rectangular over +-MPE: u = MPE / sqrt(3) (GUM 4.3.7)",
           "u_um_at_1m": (mpe_um + mpe_ppm) / SQRT3}
    if longest_mm is not None:
        mpe = mpe_um + mpe_ppm * longest_mm * 1e-3
        out.update({"longest_range_mm": longest_mm, "mpe_um_at_longest": mpe,
                    "u_um_at_longest": mpe / SQRT3})
    return out


def _distances(result) -> np.ndarray:
    from app.adjustment.network import DISTANCE

    return np.asarray(result.network.obs_kind) == DISTANCE


def _longest_range_mm(result) -> float | None:
    """The longest station-to-point range of the adjustment, mm (None without one)."""
    from app.adjustment.model import ranges

    if result is None:
        return None
    r = ranges(result.network, result.state)[_distances(result)]
    return float(r.max()) if len(r) else None


def _smallest_sigma_mm(result) -> float | None:
    """The smallest a-priori σ of a distance in the adjustment, mm."""
    if result is None:
        return None
    s = np.asarray(result.sigma, float)[_distances(result)]
    return float(s.min()) if len(s) else None


def sample_spread(table) -> dict | None:
    """The pooled standard deviation of the samples within a reading, s_p² = Σ (n_i − 1) s_i² /
    Σ (n_i − 1) over the readings of more than one sample (the journal's ``std`` and
    ``samples``), mm; None when no reading has a spread (one sample each, or a table without
    those columns)."""
    import pandas as pd

    frame = getattr(table, "frame", None)
    if frame is None or "std" not in frame or "samples" not in frame:
        return None
    s = pd.to_numeric(frame["std"], errors="coerce").to_numpy(float)
    n = pd.to_numeric(frame["samples"], errors="coerce").to_numpy(float)
    ok = np.isfinite(s) & np.isfinite(n) & (n > 1)
    if not ok.any():
        single = bool(np.any(np.isfinite(n) & (n == 1)))
        return {"readings_with_spread": 0, "note": "every reading is a single sample: no "
                "spread recorded" if single else "no spread recorded"}
    dof = float(np.sum(n[ok] - 1))
    pooled = math.sqrt(float(np.sum((n[ok] - 1) * s[ok] ** 2)) / dof)
    return {"readings_with_spread": int(ok.sum()), "pooled_std_mm": pooled,
            "dof": dof, "samples_min": int(n[ok].min()),
            "mean_std_mm": pooled / math.sqrt(float(n[ok].min()))}


__all__ = ["Budget", "mpe_statement", "sample_spread", "with_thermal"]
