"""The discrepancy workflow: predict, compare with the noise floor, locate, name, add, show the gap shrink.

:func:`analyze` takes a pose or wrench log (docs/measurement_logs.md) and the
current model (nominal plus an overlay of effects found before) and returns
the report of section 4 of the spec and the overlay with the newly named
effects added. The steps:

1. Split the rows into a fit and a held-out set (the log's ``set`` column, or
   a seeded split stratified by payload), predict every row exactly and
   whiten the residuals with each row's noise covariance (see
   :mod:`.problems`).
2. Candidate effects (the spec's vocabulary, at every joint / axis / channel /
   payload the log can see) become columns: derivatives of the exact
   prediction. A column that a plausible size of the effect leaves below the
   noise is *not observable*; columns that this log cannot tell apart
   (|cosine| > 0.995) are *aliased* and grouped.
3. Greedy forward selection (:mod:`.select`) on the fit rows, judged on the
   held-out rows; the selected effects are refined by Gauss-Newton on the
   exact model, the columns re-linearized there, and the selection repeated
   until it settles.
4. A bootstrap of the fit rows re-runs the selection; an effect is *named*
   only when it is selected in at least 80 % of resamples and is not aliased
   with another candidate.
5. Verdict from the held-out chi-square: ``none`` if nothing is named and the
   current model agrees with the noise, ``explained`` if the named effects
   bring the held-out error to the noise, ``unexplained`` otherwise; then
   nothing is named, ``partial_effects`` lists what helped most and ``where``
   says where the remaining disagreement lives.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..measurement_logs import PoseLog, WrenchLog
from ..robot.model import NominalModel, default_model
from ..blas import one_blas_thread
from .locate import Feature, channel_summary, locate, mean_summary
from .overlay import EFFECTS, Effect, Overlay, effect_label
from .problems import PLAUSIBLE, Key, PoseProblem, _Problem, make_problem
from .select import SelectionConfig, alias_groups, bootstrap_inclusion, cosine_matrix, greedy

__all__ = ["Result", "InputError", "analyze", "split_rows", "agrees_with_noise"]

# Aliases that hold for every log of a kind, with the effect the workflow names for the pair.
STRUCTURAL_ALIASES = {
    "pose": {("link_length", 6, None): ("tool_offset", "x", None)},
    "wrench": {("joint_offset", 6, None): ("sensor_rotation", "x", None)},
}
_ALIAS_WHY = {
    ("link_length", 6, None): "joint 6 rolls about its own x axis, so lengthening the last link and moving the "
                              "tool point along tool x move the tool point identically; the tool point is named",
    ("joint_offset", 6, None): "with the payload's CoM on the roll axis, a joint-6 zero offset turns the sensor "
                               "about its x axis exactly as a sensor rotation does; in a wrench log the sensor is named",
}
_NOT_OBSERVABLE_WHY = {
    ("joint_offset", 6, None): "the tool point lies on joint 6's roll axis, so its zero offset does not move it",
    ("joint_offset", 1, None): "joint 1 turns about the vertical, which does not change gravity in the sensor",
}
_GEC_NOTE = {
    "joint_offset": "a constant geometric error: an order-0 GEC calibration would absorb it",
    "link_length": "a constant geometric error: an order-0 GEC calibration would absorb it",
    "base_tilt": "a constant geometric error: an order-0 GEC calibration would absorb it",
    "tool_offset": "a constant geometric error: an order-0 GEC calibration would absorb it",
    "joint_compliance": "a load-proportional error: GEC needs its order-1 load term (g) to absorb it",
}


@dataclass
class Result:
    report: dict[str, Any]
    overlay: Overlay  # the input overlay plus the named effects
    named: list[Effect]
    plot_data: dict[str, Any] = field(default_factory=dict)


def split_rows(log: PoseLog | WrenchLog, seed: int, holdout_fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """Fit and held-out row indices: the log's ``set`` column, else a seeded split stratified by payload."""
    n = len(log)
    if log.split is not None:
        fit = np.array([i for i, s in enumerate(log.split) if s == "fit"], dtype=int)
        hold = np.array([i for i, s in enumerate(log.split) if s == "holdout"], dtype=int)
        if len(hold) < 5 or len(fit) < 20:
            raise ValueError(f"the log's set column gives {len(fit)} fit and {len(hold)} held-out rows; "
                             "at least 20 fit and 5 held-out rows are needed")
        return fit, hold
    if not (0.05 <= holdout_fraction <= 0.5):
        raise ValueError(f"the held-out fraction must be between 0.05 and 0.5, got {holdout_fraction:g}")
    rng = np.random.default_rng(seed)
    names = np.array(log.payloads)
    hold = []
    for name in sorted(set(log.payloads)):
        idx = rng.permutation(np.flatnonzero(names == name))
        k = int(round(len(idx) * holdout_fraction))
        if len(idx) >= 4:
            k = max(k, 1)
        hold.extend(idx[:k].tolist())
    hold_arr = np.array(sorted(hold), dtype=int)
    fit = np.setdiff1d(np.arange(n), hold_arr)
    return fit, hold_arr


def agrees_with_noise(whitened_rms: float, n_eq: int) -> bool:
    """Held-out whitened RMS within what noise explains: 3 sigma of chi-square plus 3 % for the noise model."""
    return whitened_rms <= 1.0 + 3.0 / math.sqrt(2.0 * max(n_eq, 1)) + 0.03


def _einsum_w(W: np.ndarray, X: np.ndarray) -> np.ndarray:
    return np.einsum("nij,nj...->ni...", W, X)


class _Fitter:
    """Exact residuals, whitened, and Gauss-Newton over a set of effects on chosen rows."""

    def __init__(self, prob: _Problem, theta0: dict) -> None:
        self.prob = prob
        self.theta0 = theta0
        self.W = prob.whiteners(theta0)
        self.meas = prob.measured()

    def residual(self, theta: dict) -> tuple[np.ndarray, np.ndarray]:
        r = self.meas - self.prob.predict(theta)
        return r, _einsum_w(self.W, r)

    def wcolumns(self, theta: dict, keys: list[Key]) -> np.ndarray:
        return _einsum_w(self.W, self.prob.columns(theta, keys))

    def gauss_newton(self, start: dict, keys: list[Key], rows: np.ndarray, iters: int = 10) -> tuple[dict, np.ndarray | None, float]:
        """Refine ``keys`` of ``start`` on ``rows``; returns theta, the covariance of the keys, chi2 on rows."""
        theta = dict(start)
        _, w = self.residual(theta)
        chi = float((w[rows] ** 2).sum())
        if not keys:
            return theta, None, chi
        cov = None
        for _ in range(iters):
            J = self.wcolumns(theta, keys)[rows].reshape(-1, len(keys))
            rv = w[rows].reshape(-1)
            delta, *_ = np.linalg.lstsq(J, rv, rcond=None)
            try:
                inv = np.linalg.inv(J.T @ J)
            except np.linalg.LinAlgError:
                inv = np.linalg.pinv(J.T @ J)
            se = np.sqrt(np.maximum(np.diag(inv), 1e-300))
            step = 1.0
            accepted = False
            for _ in range(8):
                trial = dict(theta)
                for k, dv in zip(keys, delta):
                    trial[k] = trial.get(k, 0.0) + step * dv
                _, wt = self.residual(trial)
                ct = float((wt[rows] ** 2).sum())
                if ct <= chi * (1 + 1e-12):
                    theta, w, chi, accepted = trial, wt, ct, True
                    break
                step *= 0.5
            cov = inv
            if not accepted or np.all(np.abs(step * delta) < 1e-4 * se):
                break
        J = self.wcolumns(theta, keys)[rows].reshape(-1, len(keys))
        try:
            cov = np.linalg.inv(J.T @ J)
        except np.linalg.LinAlgError:
            cov = np.linalg.pinv(J.T @ J)
        dof = max(J.shape[0] - len(keys), 1)
        cov = cov * max(chi / dof, 1.0)
        return theta, cov, chi


def _select(A: np.ndarray, b: np.ndarray, fit_eq: np.ndarray, hold_eq: np.ndarray, allowed: list[int],
            cfg: SelectionConfig):
    Af, bf = A[fit_eq], b[fit_eq]
    scale = np.linalg.norm(Af, axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    G = (Af.T @ Af) / np.outer(scale, scale)
    g = (Af.T @ bf) / scale
    return greedy(G, g, float(bf @ bf), float(fit_eq.sum()), A[hold_eq] / scale, b[hold_eq], allowed, cfg)


def _nice_joint(model: NominalModel, j: int) -> str:
    name = model.joints[j].name
    parts = name.split("_", 1)
    return parts[1].replace("_", " ") if len(parts) == 2 and parts[0].startswith("j") else name


def _features(prob: _Problem, theta0: dict) -> list[Feature]:
    model = prob.nominal
    feats = [Feature(f"q{j + 1}", f"q{j + 1} ({_nice_joint(model, j)})", np.degrees(prob.q[:, j]),
                     fmt=lambda v: f"{v:.0f}°") for j in range(6)]
    if len(set(prob.payloads)) > 1:
        feats.append(Feature("payload", "payload", np.array(prob.payloads), categorical=True))
    if isinstance(prob, PoseProblem):
        xyz = prob.xyz
        feats.append(Feature("reach", "reach (horizontal distance of the tool from the base axis)",
                             np.hypot(xyz[:, 0], xyz[:, 1]), fmt=lambda v: f"{v:.2f} m"))
        feats.append(Feature("height", "tool height z", xyz[:, 2], fmt=lambda v: f"{v:+.2f} m"))
        prob.covariance(theta0)
        lever = np.linalg.norm(prob.joint_jacobian, axis=1)  # |d tool / d q_j| = distance of the tool from axis j
        for j in range(1, 6):  # joint 1's lever is the reach
            if np.ptp(lever[:, j]) > 1e-3:
                feats.append(Feature(f"lever{j + 1}", f"distance of the tool from the {_nice_joint(model, j)} axis (joint {j + 1})",
                                     lever[:, j], fmt=lambda v: f"{v:.2f} m"))
    else:
        g = prob.gravity_in_sensor(theta0)  # type: ignore[attr-defined]
        for k, a in enumerate("xyz"):
            feats.append(Feature(f"gravity_sensor_{a}", f"component of gravity along the sensor's {a} axis",
                                 g[:, k], fmt=lambda v: f"{v:+.2f} g"))
    return feats


def _effect_dict(key: Key, value: float, se: float | None) -> dict[str, Any]:
    eid, where, payload = key
    d: dict[str, Any] = {"id": eid, "where": where, "value": float(value),
                         "stderr": float(se) if se is not None else None}
    if payload is not None:
        d["payload"] = payload
    return d


def _fmt_value(key: Key, v: float) -> str:
    eid = key[0]
    unit = EFFECTS[eid].unit
    if unit == "rad":
        return f"{v * 1e3:.3g} mrad"
    if unit == "m":
        return f"{v * 1e3:.3g} mm"
    if unit == "rad/Nm":
        return f"{v:.3g} rad/Nm"
    if eid == "sensor_bias":
        return f"{v:.3g} {'N' if key[1].startswith('f') else 'Nm'}"
    return f"{v:.3g} {unit}"


def analyze(log: PoseLog | WrenchLog, nominal: NominalModel | None = None, overlay: Overlay | None = None, *,
            seed: int = 0, holdout_fraction: float = 0.25, config: SelectionConfig | None = None,
            source: str | None = None) -> Result:
    """Run the discrepancy workflow on a validated log; see the module docstring."""
    with one_blas_thread():
        return _analyze(log, nominal, overlay, seed=seed, holdout_fraction=holdout_fraction, config=config,
                        source=source)


def _analyze(log: PoseLog | WrenchLog, nominal: NominalModel | None, overlay: Overlay | None, *,
             seed: int, holdout_fraction: float, config: SelectionConfig | None, source: str | None) -> Result:
    t_start = time.perf_counter()
    nominal = nominal or default_model()
    overlay = overlay or Overlay(nominal_model=nominal.name)
    cfg = config or SelectionConfig()
    prob = make_problem(log, nominal)
    kind, N, d = prob.kind, prob.n, prob.d
    distinct = len({tuple(np.round(q / prob.step).astype(np.int64)) for q in prob.q})
    if distinct < 10:
        raise InputError(f"the log holds only {distinct} distinct joint configuration{'s' if distinct > 1 else ''}; "
                         "comparing a model needs at least 10, spread over the workspace")
    fit_rows, hold_rows = split_rows(log, seed, holdout_fraction)
    theta0 = {k: v for k, v in overlay.totals().items()}
    F = _Fitter(prob, theta0)
    r0, w0 = F.residual(theta0)
    _check_units(prob, r0)
    eq_row = np.repeat(np.arange(N), d)
    fit_eq = np.isin(eq_row, fit_rows)
    hold_eq = np.isin(eq_row, hold_rows)
    n_hold_eq = int(hold_eq.sum())

    # ---- candidates: observability and aliasing on this log
    cands = prob.candidates()
    A0 = F.wcolumns(theta0, cands)
    Af = A0.reshape(N * d, -1)[fit_eq]
    per_eq = np.linalg.norm(Af, axis=0) / math.sqrt(max(int(fit_eq.sum()), 1))
    observable = [i for i, k in enumerate(cands) if per_eq[i] * PLAUSIBLE[k[0]] > 1e-3]
    not_observable = []
    for i, k in enumerate(cands):
        if i not in observable:
            why = _NOT_OBSERVABLE_WHY.get(k, "a plausible size of it changes no logged measurement beyond 0.1 % of the noise")
            if k[0] == "payload_com":
                why = f"payload {k[2]} has no mass in the nominal model, so its CoM exerts nothing"
            not_observable.append({"id": k[0], "where": k[1], **({"payload": k[2]} if k[2] else {}), "reason": why})
    groups = alias_groups(Af, observable, cfg.alias_cos)
    cosm = cosine_matrix(Af)
    rep_of: dict[int, int] = {}
    aliases: dict[int, list[int]] = {}
    nameable: dict[int, bool] = {}
    alias_notes: list[dict] = []
    struct = STRUCTURAL_ALIASES[kind]
    for grp in groups:
        if len(grp) == 1:
            rep_of[grp[0]] = grp[0]
            nameable[grp[0]] = True
            continue
        keys = [cands[i] for i in grp]
        rep = grp[0]
        resolved = False
        if len(grp) == 2 and (struct.get(keys[0]) == keys[1] or struct.get(keys[1]) == keys[0]):
            rep = grp[0] if struct.get(keys[1]) == keys[0] else grp[1]
            resolved = True
        for i in grp:
            rep_of[i] = rep
        aliases[rep] = [i for i in grp if i != rep]
        nameable[rep] = resolved
        other = [i for i in grp if i != rep]
        why = _ALIAS_WHY.get(cands[other[0]], "") if resolved else \
            "their effects on this log's measurements cannot be told apart (|cosine| > %.3f)" % cfg.alias_cos
        alias_notes.append({"effects": [effect_label(*cands[i]) for i in grp],
                            "cosine": float(max(abs(cosm[a, b]) for a in grp for b in grp if a != b)),
                            "named_as": effect_label(*cands[rep]) if resolved else None, "reason": why})
    reps = sorted(set(rep_of.values()))
    keys = [cands[i] for i in reps]
    K = len(keys)

    # ---- selection, refined on the exact model and re-linearized until it settles
    A = A0[:, :, reps]
    theta = dict(theta0)
    w = w0
    S: list[int] = []
    steps = []
    for it in range(3):
        if it > 0:
            A = F.wcolumns(theta, keys)
        delta = np.array([theta.get(k, 0.0) - theta0.get(k, 0.0) for k in keys])
        b = w.reshape(-1) + A.reshape(N * d, K) @ delta
        steps = _select(A.reshape(N * d, K), b, fit_eq, hold_eq, list(range(K)), cfg)
        S_new = [s.index for s in steps]
        if it > 0 and set(S_new) == set(S):
            break
        S = S_new
        start = dict(theta0)
        if S:
            Asub = A.reshape(N * d, K)[fit_eq][:, S]
            lin, *_ = np.linalg.lstsq(Asub, b[fit_eq], rcond=None)
            for s, v in zip(S, lin):
                start[keys[s]] = theta0.get(keys[s], 0.0) + float(v)
        theta, _, _ = F.gauss_newton(start, [keys[s] for s in S], fit_rows)
        _, w = F.residual(theta)
    step_of = {s.index: s for s in steps}

    # ---- bootstrap inclusion at the final linearization
    A = F.wcolumns(theta, keys)
    delta = np.array([theta.get(k, 0.0) - theta0.get(k, 0.0) for k in keys])
    b = w.reshape(-1) + A.reshape(N * d, K) @ delta
    rng = np.random.default_rng(seed + 7919)
    incl = bootstrap_inclusion(A.reshape(N * d, K), b, eq_row, fit_rows, hold_rows, list(range(K)), cfg, rng)
    cos_r = cosine_matrix(A.reshape(N * d, K)[fit_eq])

    named_idx = [s for s in S if incl[s] >= cfg.min_inclusion and nameable[reps[s]]]
    not_named: list[dict] = []
    for s in S:
        if s in named_idx:
            continue
        k = keys[s]
        if not nameable[reps[s]]:
            reason = ("aliased: " + " / ".join(effect_label(*cands[i]) for i in [reps[s]] + aliases[reps[s]])
                      + " cannot be told apart on this log")
        else:
            partners = [j for j in range(K) if j != s and abs(cos_r[s, j]) > 0.9]
            both = [j for j in partners if incl[s] + incl[j] >= cfg.min_inclusion]
            reason = f"unstable: selected in {incl[s]:.0%} of bootstrap resamples (needs {cfg.min_inclusion:.0%})"
            if both:
                reason += "; it trades places with " + ", ".join(
                    f"{effect_label(*keys[j])} (|cosine| {abs(cos_r[s, j]):.3f})" for j in both) + \
                    ": this log cannot tell them apart"
        not_named.append({**_effect_dict(k, theta.get(k, 0.0) - theta0.get(k, 0.0), None), "reason": reason,
                          "bootstrap_inclusion": float(incl[s])})

    # ---- final fits: the named effects; and all selected (what helped most)
    named_keys = [keys[s] for s in named_idx]
    start = dict(theta0)
    for k in named_keys:
        start[k] = theta[k]
    theta_named, cov_named, _ = F.gauss_newton(start, named_keys, fit_rows)
    sel_keys = [keys[s] for s in S]
    theta_sel, cov_sel, _ = (theta, None, 0.0) if not S else F.gauss_newton(theta, sel_keys, fit_rows)

    def wrms(th: dict, rows_eq: np.ndarray) -> float:
        _, ww = F.residual(th)
        return float(np.sqrt(np.mean(ww.reshape(-1)[rows_eq] ** 2)))

    wb = wrms(theta0, hold_eq)
    wa_named = wrms(theta_named, hold_eq)
    lof_before = _lack_of_fit(F, prob, theta0, [], cfg.alpha_lack_of_fit)
    lof_named = _lack_of_fit(F, prob, theta_named, named_keys, cfg.alpha_lack_of_fit) if named_keys else lof_before
    if named_keys and agrees_with_noise(wa_named, n_hold_eq) and lof_named["p_value"] > cfg.alpha_lack_of_fit:
        verdict = "explained"
    elif not named_keys and agrees_with_noise(wb, n_hold_eq) and lof_before["p_value"] > cfg.alpha_lack_of_fit:
        verdict = "none"
    else:
        verdict = "unexplained"
    theta_after = theta_named if verdict != "unexplained" else theta_sel
    after_keys = named_keys if verdict != "unexplained" else sel_keys
    wa = wrms(theta_after, hold_eq)
    lof_after = lof_named if verdict != "unexplained" or after_keys == named_keys else \
        _lack_of_fit(F, prob, theta_after, after_keys, cfg.alpha_lack_of_fit)

    # ---- figures in report units (held-out rows)
    cov = prob.covariance(theta0)
    r_after, w_after = F.residual(theta_after)
    scale = prob.scale()
    if kind == "pose":
        def rms(r: np.ndarray, rows: np.ndarray) -> float:
            return float(np.sqrt(np.mean(np.sum(r[rows] ** 2, axis=1))))
        floor = float(np.sqrt(np.mean(np.trace(cov[hold_rows], axis1=1, axis2=2))))
        per_ch_floor = np.sqrt(np.mean(np.diagonal(cov[hold_rows], axis1=1, axis2=2), axis=0))
        per_ch = lambda r: np.sqrt(np.mean(r[hold_rows] ** 2, axis=0))  # noqa: E731
        row_mag = lambda r: np.sum(r**2, axis=1)  # noqa: E731
        row_floor = np.trace(cov, axis1=1, axis2=2)
        unit = lambda v: f"{v * 1e3:.2f} mm"  # noqa: E731
    else:
        def rms(r: np.ndarray, rows: np.ndarray) -> float:
            return float(np.sqrt(np.mean((r[rows] / scale) ** 2)))
        diag_n = np.diagonal(cov, axis1=1, axis2=2) / scale**2
        floor = float(np.sqrt(np.mean(diag_n[hold_rows])))
        per_ch_floor = np.sqrt(np.mean(diag_n[hold_rows], axis=0))
        per_ch = lambda r: np.sqrt(np.mean((r[hold_rows] / scale) ** 2, axis=0))  # noqa: E731
        row_mag = lambda r: np.mean((r / scale) ** 2, axis=1)  # noqa: E731
        row_floor = np.mean(diag_n, axis=1)
        unit = lambda v: f"{v:.2f} σ"  # noqa: E731
    rms_before = rms(r0, hold_rows)
    rms_after = rms(r_after, hold_rows)

    # ---- effects, with their evidence
    def effect_entries(ks: list[Key], th: dict, cv: np.ndarray | None) -> list[dict]:
        out = []
        for n, k in enumerate(ks):
            s = keys.index(k)
            se = float(np.sqrt(cv[n, n])) if cv is not None else None
            e = _effect_dict(k, th[k] - theta0.get(k, 0.0), se)
            st = step_of.get(s)
            e.update({
                "unit": _unit(k),
                "meaning": EFFECTS[k[0]].meaning,
                "in_vocabulary": EFFECTS[k[0]].vocabulary,
                "bootstrap_inclusion": float(incl[s]),
                "delta_chi2_fit": float(st.delta_chi2_fit) if st else None,
                "p_value": float(st.p_value) if st else None,
                "heldout_z": float(st.z_holdout) if st else None,
            })
            al = aliases.get(reps[s], [])
            if al:
                e["aliased_with"] = [_effect_dict(cands[i], th[k] - theta0.get(k, 0.0), se) for i in al]
                e["note"] = _ALIAS_WHY.get(cands[al[0]], "")
            corr = [j for j in range(K) if j != s and abs(cos_r[s, j]) > 0.9]
            if corr:
                e["correlated_with"] = [{"effect": effect_label(*keys[j]), "cosine": float(cos_r[s, j])} for j in corr]
            if k[0] in _GEC_NOTE and kind == "pose":
                e["gec"] = _GEC_NOTE[k[0]]
            out.append(e)
        return out

    named_entries = effect_entries(named_keys, theta_named, cov_named) if verdict == "explained" else []
    masses = [e for e in named_entries if e["id"] == "payload_mass" and nominal.payload(e["payload"]).mass_kg > 0]
    if len(masses) >= 2:
        rel = [e["value"] / nominal.payload(e["payload"]).mass_kg for e in masses]
        if max(rel) - min(rel) < 0.2 * max(abs(r) for r in rel):
            note = (f"every payload reads heavier by the same fraction ({np.mean(rel):+.2%}); a gain error of the wrist "
                    "sensor's calibration would do exactly this, and this log cannot tell the two apart")
            for e in masses:
                e["note"] = note
    partial_entries = effect_entries(sel_keys, theta_sel, cov_sel) if verdict == "unexplained" and S else []

    # ---- where
    feats = _features(prob, theta0)
    where: list[dict] = []
    ratio_b = rms_before / floor
    if verdict == "none":
        where.append({"feature": "all", "stage": "before", "statistic": f"held-out RMS / noise floor = {ratio_b:.2f}",
                      "detail": f"the model agrees with the measurements to within the noise "
                                f"({unit(rms_before)} against a {unit(floor)} floor); no effect is needed"})
    else:
        where.append({"feature": "all", "stage": "before", "statistic": f"held-out RMS / noise floor = {ratio_b:.2f}",
                      "detail": f"held-out RMS {unit(rms_before)} against a noise floor of {unit(floor)}"})
    located_before: list[dict] = []
    if verdict != "none":
        where += [{**e, "stage": "before"} for e in _component_entries(prob, r0, cov)]
        score0 = np.sqrt(np.mean(w0**2, axis=1))
        located_before = locate(feats, score0, row_mag(r0), row_floor, unit)
        where += [{**e, "stage": "before"} for e in located_before]
    hints: list[dict] = []
    located_after: list[dict] = []
    if verdict == "explained":
        where.append({"feature": "all", "stage": "after",
                      "statistic": f"held-out RMS / noise floor = {rms_after / floor:.2f}",
                      "detail": f"with {', '.join(effect_label(*k) for k in named_keys)} added the held-out RMS is "
                                f"{unit(rms_after)}, at the noise floor ({unit(floor)})"})
    elif verdict == "unexplained":
        helped = (", ".join(effect_label(*k) for k in sel_keys) if sel_keys else "no known effect")
        where.append({"feature": "all", "stage": "after",
                      "statistic": f"held-out RMS / noise floor = {rms_after / floor:.2f}",
                      "detail": (f"the best set of known effects ({helped}) leaves {unit(rms_after)} against a "
                                 f"{unit(floor)} floor: the disagreement is real but no known effect explains it; "
                                 "nothing is named") if not agrees_with_noise(wa, n_hold_eq) else
                                (f"the best set of known effects ({helped}) leaves {unit(rms_after)}, near the "
                                 f"{unit(floor)} floor in size, but what is left is structured, not noise (lack-of-fit "
                                 "test below): no known effect explains it; nothing is named")})
        if lof_after["p_value"] <= cfg.alpha_lack_of_fit:
            top = lof_after["groups"][0] if lof_after["groups"] else None
            where.append({"feature": top["pattern"] if top else "all", "stage": "after",
                          "statistic": f"lack of fit: Δχ² = {lof_after['delta_chi2']:.0f} over {lof_after['dof']} "
                                       f"smooth patterns (p = {lof_after['p_value']:.1e})",
                          "detail": "the remaining residual is structured, not noise" +
                                    (f": it follows {top['label']} most (Δχ² = {top['delta_chi2']:.0f} of "
                                     f"{top['dof']} patterns)" if top else "")})
        where += [{**e, "stage": "after"} for e in _component_entries(prob, r_after, cov)]
        score_a = np.sqrt(np.mean(w_after**2, axis=1))
        located_after = locate(feats, score_a, row_mag(r_after), row_floor, unit)
        where += [{**e, "stage": "after"} for e in located_after]
        hints = _hints(F, prob, theta_after, after_keys, w_after, N, d)
        where += [{**h_, "stage": "after"} for h_ in hints]
        for nn in not_named:
            if nn["reason"].startswith("aliased") or "cannot tell them apart" in nn["reason"]:
                where.append({"feature": effect_label(nn["id"], nn["where"], nn.get("payload")), "stage": "after",
                              "statistic": f"bootstrap inclusion {nn['bootstrap_inclusion']:.0%}",
                              "detail": nn["reason"]})

    if verdict == "unexplained":  # the selected effects are listed as partial_effects, not again here
        not_named = [nn for nn in not_named if nn["reason"].startswith("aliased") or "cannot tell them apart" in nn["reason"]]
    named_effects = [Effect(e["id"], e["where"], e["value"], e.get("payload"), e["stderr"]) for e in named_entries]
    new_overlay = overlay.plus(named_effects, note=(f"{source}: " if source else "") + verdict +
                               (" (" + ", ".join(effect_label(*k) for k in named_keys) + ")" if named_effects else ""))
    report: dict[str, Any] = {
        "kind": kind,
        "n_samples": N,
        "n_fit": int(len(fit_rows)),
        "n_holdout": int(len(hold_rows)),
        "noise_floor_rms": floor,
        "rms_before": rms_before,
        "rms_after": rms_after,
        "rms_after_model": "nominal + overlay + the named effects" if verdict != "unexplained" else
                           "nominal + overlay + partial_effects (what helped most; nothing is named)",
        "verdict": verdict,
        "effects": named_entries,
        "where": where,
        "units": "m (RMS 3-D tool position error)" if kind == "pose" else
                 "RMS over the six channels of residual / sigma (sigma = Table 2 sigma / 10)",
        "per_axis" if kind == "pose" else "per_channel": {
            "names": list(prob.channel_names),
            "rms_before": per_ch(r0).tolist(),
            "rms_after": per_ch(r_after).tolist(),
            "noise_floor": per_ch_floor.tolist(),
        },
        "whitened_rms_before": wb,
        "whitened_rms_after": wa,
        "agreement_limit_whitened": 1.0 + 3.0 / math.sqrt(2.0 * max(n_hold_eq, 1)) + 0.03,
        "lack_of_fit_before": lof_before,
        "lack_of_fit_after": lof_after,
        "partial_effects": partial_entries,
        "not_named": not_named,
        "aliased": alias_notes,
        "not_observable": not_observable,
        "candidates": [effect_label(*k) for k in keys],
        "hints": hints,
        "noise_model": ((f"theodolite sigma {nominal.theodolite_stddev_m * 1e3:.2f} mm per axis" if kind == "pose" else
                         "wrist sensor sigma = Table 2 sigma / 10 per channel (mean of 100 readings)")
                        + (f" plus resolver quantization (one count = 2 pi / {nominal.resolver_counts_per_rev}, uniform) "
                           + ("through the tool Jacobian" if kind == "pose" else "through the sensor's orientation")
                           if prob.quantized else
                           f"; the joint readings are not whole resolver counts ({prob.on_grid_share:.0%} are), so no "
                           "quantization noise is assumed")),
        "selection": {
            "method": "greedy forward selection on the fit rows, F-test then held-out improvement; Gauss-Newton on the "
                      "exact model; bootstrap of the fit rows",
            "alpha_per_step": cfg.alpha_family / max(K, 1), "z_holdout": cfg.z_holdout, "bootstrap": cfg.bootstrap,
            "min_inclusion": cfg.min_inclusion, "alias_cosine": cfg.alias_cos, "split_seed": seed,
            "split": "log set column" if log.split is not None else f"seeded, {holdout_fraction:.0%} held out per payload",
        },
        "model": {"nominal": nominal.name, "overlay_effects": [e.as_dict() for e in overlay.effects]},
        "wall_time_s": time.perf_counter() - t_start,
    }
    plot_data = {
        "kind": kind, "features": feats, "r_before": r0, "r_after": r_after, "w_before": w0, "w_after": w_after,
        "row_mag": row_mag, "row_floor": row_floor, "per_ch_before": per_ch(r0), "per_ch_after": per_ch(r_after),
        "per_ch_floor": per_ch_floor, "channel_names": prob.channel_names, "floor": floor,
        "located": [e["feature"] for e in (located_before or located_after)],
        "located_after": [e["feature"] for e in located_after],
        "verdict": verdict, "after_label": ", ".join(effect_label(*k) for k in after_keys) or "no effect",
    }
    return Result(report, new_overlay, named_effects, plot_data)


def _lack_of_fit(F: _Fitter, prob: _Problem, theta: dict, keys: list[Key], alpha: float) -> dict[str, Any]:
    """F-test of the whitened residual (all rows) against generic smooth patterns, beyond the fitted effects."""
    from scipy import stats

    _, w = F.residual(theta)
    y = w.reshape(-1)
    n_eq = y.size
    base = F.wcolumns(theta, keys).reshape(n_eq, len(keys)) if keys else np.zeros((n_eq, 0))
    groups = [(name, label, _einsum_w(F.W, cols).reshape(n_eq, -1)) for name, label, cols in prob.pattern_groups(theta)]
    X_all = np.column_stack([base] + [g[2] for g in groups])
    nrm = np.linalg.norm(X_all, axis=0)
    nrm = np.where(nrm > 0, nrm, 1.0)
    Xn = X_all / nrm
    G = Xn.T @ Xn  # one Gram matrix; every test is a sub-block of it
    gy = Xn.T @ y
    yy = float(y @ y)
    nb = base.shape[1]
    spans, at = [], nb
    for g in groups:
        spans.append(np.arange(at, at + g[2].shape[1]))
        at += g[2].shape[1]

    def fit(cols: np.ndarray) -> tuple[float, int]:
        if cols.size == 0:
            return yy, 0
        vals, vecs = np.linalg.eigh(G[np.ix_(cols, cols)])
        keep = vals > 1e-11 * max(float(vals.max()), 1e-300)
        proj = vecs[:, keep].T @ gy[cols]
        return yy - float(np.sum(proj**2 / vals[keep])), int(keep.sum())

    base_cols = np.arange(nb)
    chi_b, rank_b = fit(base_cols)

    def test(cols: np.ndarray) -> tuple[float, int, float]:
        chi_f, rank_f = fit(np.concatenate([base_cols, cols]))
        dof = rank_f - rank_b
        if dof <= 0:
            return 0.0, 0, 1.0
        dchi = max(chi_b - chi_f, 0.0)
        Fv = (dchi / dof) / max(chi_f / max(n_eq - rank_f, 1), 1e-300)
        return dchi, dof, float(stats.f.sf(Fv, dof, max(n_eq - rank_f, 1)))

    if not groups:
        return {"delta_chi2": 0.0, "dof": 0, "p_value": 1.0, "groups": []}
    dchi, dof, p = test(np.concatenate(spans))
    per = []
    for (name, label, _), cols in zip(groups, spans):
        dg, dfg, pg = test(cols)
        per.append({"pattern": name, "label": label, "delta_chi2": dg, "dof": dfg, "p_value": pg})
    per.sort(key=lambda e: e["p_value"])
    return {"delta_chi2": dchi, "dof": dof, "p_value": p, "alpha": alpha, "groups": per[:3]}


def _component_entries(prob: _Problem, r: np.ndarray, cov: np.ndarray) -> list[dict]:
    """Which axes / channels carry the residual, in which direction of the arm, and any constant offset."""
    out = _component_entries_raw(prob, r, cov)
    for e in out:
        e.pop("hot", None)
    return out


def _component_entries_raw(prob: _Problem, r: np.ndarray, cov: np.ndarray) -> list[dict]:
    out = []
    var = np.diagonal(cov, axis1=1, axis2=2)
    if isinstance(prob, PoseProblem):
        mm = lambda v: f"{v * 1e3:.2f} mm"  # noqa: E731
        e = channel_summary(AXES_NAMES, r, var, mm, "axis", "axes")
        if e:
            out.append(e)
        p = prob.predict({})
        ur = np.column_stack([p[:, 0], p[:, 1], np.zeros(len(p))])
        ur /= np.maximum(np.linalg.norm(ur, axis=1, keepdims=True), 1e-9)
        ut = np.column_stack([-ur[:, 1], ur[:, 0], np.zeros(len(p))])
        uz = np.tile([0.0, 0.0, 1.0], (len(p), 1))
        R = np.stack([ur, ut, uz], axis=1)  # rows: radial, sideways, vertical
        ra = np.einsum("nij,nj->ni", R, r)
        va = np.diagonal(np.einsum("nij,njk,nlk->nil", R, cov, R), axis1=1, axis2=2)
        e = channel_summary(("radial", "sideways", "vertical"), ra, va, mm, "arm direction", "arm directions")
        if e:
            hot = set(e["hot"])
            if "sideways" not in hot:
                e["detail"] += (" — the disagreement lies in the arm's vertical plane (radial: away from the base's "
                                "vertical axis), where the pitch joints, links and their compliance act")
            elif hot == {"sideways"}:
                e["detail"] += " — the disagreement is sideways (along the azimuth): the azimuth joint, base tilt or wrist"
            out.append(e)
        e = mean_summary(AXES_NAMES, r, var, lambda i, v: f"{v * 1e3:+.2f} mm",
                         lambda nm, v: f"on average the tool is measured {v} along base {nm} from the model", "mean offset")
        if e:
            out.append(e)
    else:
        sig = prob.scale()
        e = channel_summary(CHANNEL_NAMES, r / sig, var / sig**2, lambda v: f"{v:.2f} σ", "channel", "channels")
        if e:
            out.append(e)
        e = mean_summary(CHANNEL_NAMES, r, var, lambda i, v: f"{v:+.3g} {'N' if i < 3 else 'Nm'}",
                         lambda nm, v: f"{nm} reads {v} more than the model on average", "mean offset")
        if e:
            out.append(e)
    return out


AXES_NAMES = ("x", "y", "z")
CHANNEL_NAMES = ("fx", "fy", "fz", "tx", "ty", "tz")


class InputError(ValueError):
    """The log cannot be compared with the model at all (wrong units, no variety); the message says why."""


def _check_units(prob: _Problem, r0: np.ndarray) -> None:
    """Gaps no model error makes mean the log is in other units or frames than the spec's."""
    if isinstance(prob, PoseProblem):
        gap = float(np.sqrt(np.mean(np.sum(r0**2, axis=1))))
        if gap > 0.2:
            scale = float(np.median(np.linalg.norm(prob.xyz, axis=1)) /
                          max(np.median(np.linalg.norm(prob.predict({}), axis=1)), 1e-9))
            hint = " (they are about 1000 times too large: millimetres?)" if 300 < scale < 3000 else ""
            raise InputError(f"the measured tool positions are {gap:.3g} m RMS from the model's; no model error is that "
                             f"large: x, y, z must be metres in the base frame{hint}")
    else:
        f_gap = float(np.sqrt(np.mean(r0[:, :3] ** 2)))
        t_gap = float(np.sqrt(np.mean(r0[:, 3:] ** 2)))
        if f_gap > 1000.0 or t_gap > 300.0:
            raise InputError(f"the wrench readings are {f_gap:.3g} N and {t_gap:.3g} Nm RMS from the model's; no model "
                             "error is that large: fx, fy, fz must be N and tx, ty, tz Nm, zeroed, in the wrist_sensor frame")


def _unit(k: Key) -> str:
    if k[0] == "sensor_bias":
        return "N" if str(k[1]).startswith("f") else "Nm"
    return EFFECTS[k[0]].unit


_HINT_TEXT = {
    "cyclic_error": ("q{w}", "the remaining residual follows sin(q{w}): a cyclic error of joint {w} "
                             "(reading = true + A·sin(true), A ≈ {v}) would remove {share:.0%} of the excess; "
                             "cyclic joint errors are outside the effect vocabulary"),
    "cyclic_error_cos": ("q{w}", "the remaining residual follows cos(q{w}): a cyclic error of joint {w} "
                                 "(reading = true + A·cos(true), A ≈ {v}) would remove {share:.0%} of the excess; "
                                 "cyclic joint errors are outside the effect vocabulary"),
    "joint_scale": ("q{w}", "the remaining residual grows in proportion to q{w}: a scale (gain) error of joint {w}'s "
                            "resolver (≈ {v} of the angle) would remove {share:.0%} of the excess; resolver scale "
                            "errors are outside the effect vocabulary"),
    "channel_gain": ("{w}", "the remaining residual is proportional to the {w} reading itself: a calibration gain "
                            "error of that channel (≈ {v}) would remove {share:.0%} of the excess; sensor gain errors "
                            "are outside the effect vocabulary"),
}


def _hints(F: _Fitter, prob: _Problem, theta: dict, keys: list[Key], w_after: np.ndarray, N: int, d: int) -> list[dict]:
    """Out-of-vocabulary patterns that would explain much of what is left (described, never named)."""
    diags = prob.diagnostics(theta)
    if not diags:
        return []
    y = w_after.reshape(-1)
    n_eq = y.size
    excess = float(y @ y) - n_eq
    if excess <= 3.0 * math.sqrt(2 * n_eq):
        return []
    base = F.wcolumns(theta, keys).reshape(n_eq, len(keys)) if keys else np.zeros((n_eq, 0))
    scored = []
    for did, where, col in diags:
        c = _einsum_w(F.W, col).reshape(-1)
        X = np.column_stack([base, c]) if keys else c[:, None]
        coef, *_ = np.linalg.lstsq(X, y, rcond=None)
        drop = float(y @ y - np.sum((y - X @ coef) ** 2))
        scored.append((drop, did, where, float(coef[-1])))
    scored.sort(key=lambda t: -t[0])
    out = []
    for drop, did, where, v in scored[:2]:
        share = drop / excess
        if share < 0.3:
            continue
        feat, text = _HINT_TEXT[did]
        val = f"{v * 1e3:.3g} mrad" if did.startswith("cyclic") else f"{v:+.2%}"
        out.append({"feature": feat.format(w=where), "statistic": f"explains {min(share, 1.0):.0%} of the excess chi-square",
                    "detail": text.format(w=where, v=val, share=min(share, 1.0)), "pattern": f"{did} {where}",
                    "value": v})
    return out
