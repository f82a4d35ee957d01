"""Geometric and Elastic Error Compensation (GEC), thesis eq. 3-8 to 3-11.

Model
-----
Each joint frame (the six joint placements of the URDF) and the tool frame
carry six small "generalized errors" (three translations, three rotations, in
the frame's own axes). Each generalized error is a polynomial in that frame's
joint angle ``q_k`` and its load ``g_k`` (eq. 3-10), where ``g_k`` [kNm] is the
nominal holding torque of joint ``k`` with the logged payload: the task wrench
as the joint feels it, which is what drives elastic errors.

- order 0: ``1``
- order 1: ``1, q_k, g_k``
- order 2: ``1, q_k, g_k, q_k^2, q_k g_k, g_k^2``

The tool-position error is linear in the coefficients (eq. 3-11): the
position rows of pinocchio's frame kinematic regressor
(``computeFrameKinematicRegressor``) times the features. Position-only
measurements (theodolites) leave many coefficients unidentifiable, so the fit
keeps a set of base parameters chosen by column-pivoted QR on the
column-scaled regressor, reports its rank and condition number, and sets the
others to zero. A log whose rows also sight targets 2 and 3 on the tool
(``PoseLog.targets_m``) adds their rows (a point at ``R o`` moves by
``v + w x R o``), which identifies the tool's rotation error as well; only
such a model corrects orientation (:attr:`GECModel.corrects_orientation`).

Compensation
------------
The identified model predicts where the real tool is for given resolver
angles. To reach a desired point, the commanded angles are corrected by a
fixed-point iteration on the nominal inverse kinematics until the *predicted
real* tool point is on the target (thesis Figure 17), and, for a model fitted
on three targets, the predicted real tool orientation too.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import scipy.linalg

from ..measurement_logs import TARGET_OFFSETS_M, PoseLog
from ..provenance import Provenance
from .ik import solve_ik
from .kinematics import Kinematics
from .model import NominalModel, default_model

__all__ = [
    "GECError",
    "GECModel",
    "FitReport",
    "FEATURES",
    "fit_gec",
    "gec_features",
    "gec_regressor",
    "apply_twist",
    "min_poses",
    "structural_rank",
    "CALIBRATION_FORMAT",
]

CALIBRATION_FORMAT = "autoinsert-gec"
CALIBRATION_VERSION = 1
FEATURES = {
    0: ("1",),
    1: ("1", "q", "g"),
    2: ("1", "q", "g", "q^2", "q*g", "g^2"),
}
FRAMES = ("j1", "j2", "j3", "j4", "j5", "j6", "tool")
COMPONENTS = ("dx", "dy", "dz", "rx", "ry", "rz")


class GECError(ValueError):
    """The calibration data cannot support the requested model (too few poses, rank-deficient, ...)."""


def _model_hash(model: NominalModel) -> str:
    src = repr([(j.name, j.origin_xyz_m, j.origin_rpy_rad, j.axis) for j in model.joints] + [model.frames])
    return hashlib.sha256(src.encode()).hexdigest()[:16]


def gec_features(q_rad: np.ndarray, g_knm: np.ndarray, order: int) -> np.ndarray:
    """(7, F) feature values per frame for one pose; the tool frame uses joint 6's angle and load."""
    names = FEATURES[order]
    out = np.empty((7, len(names)))
    qk = out[:, 1] if order else np.empty(7)
    gk = out[:, 2] if order else np.empty(7)
    qk[:6] = q_rad
    qk[6] = q_rad[5]
    gk[:6] = g_knm
    gk[6] = g_knm[5]
    out[:, 0] = 1.0
    if order == 2:
        np.multiply(qk, qk, out=out[:, 3])
        np.multiply(qk, gk, out=out[:, 4])
        np.multiply(gk, gk, out=out[:, 5])
    return out


class _Regressor:
    """Builds the regressor rows of the generalized errors for poses, reusing pinocchio models per payload."""

    def __init__(self, model: NominalModel) -> None:
        self.model = model
        self._kin: dict[str, Kinematics] = {}
        self._geom = Kinematics(model)  # kinematics do not depend on the payload

    def gravity_knm(self, q: np.ndarray, payload: str) -> np.ndarray:
        if payload not in self._kin:
            self._kin[payload] = Kinematics(self.model, payload)
        return self._kin[payload].gravity_torque(q) / 1000.0

    def twist_rows(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The (6, 42) regressor of the 42 generalized errors at ``q``: the tool point's displacement (rows 0-2)
        and the tool's rotation (rows 3-5, a rotation vector), base axes; and the nominal tool pose (4x4)."""
        k = self._geom
        pin.forwardKinematics(k.pin_model, k.data, q)
        fid = k.frame_id("tool")
        pin.updateFramePlacement(k.pin_model, k.data, fid)
        R = k.data.oMf[fid].rotation
        rows = np.zeros((6, 42))
        rows[:, :36] = pin.computeFrameKinematicRegressor(k.pin_model, k.data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        rows[:3, 36:39] = R  # tool-frame translation errors, in tool axes
        rows[3:, 39:] = R  # tool-frame rotation errors, about tool axes
        return rows, k.data.oMf[fid].homogeneous

    def points_and_rows(self, q: np.ndarray, payload: str, order: int,
                        offsets_m: tuple[tuple[float, float, float], ...] = ()) -> tuple[np.ndarray, np.ndarray]:
        """Nominal positions (1+k, 3) of the tool point and of the targets at ``offsets_m`` (tool frame), and
        their regressor rows (3(1+k), 7*6*F) at ``q``: a point at ``R o`` from the tool point moves by
        ``v + w x (R o)``."""
        twist, T = self.twist_rows(q)
        feats = gec_features(q, self.gravity_knm(q, payload), order)  # (7, F)
        pts, blocks = [T[:3, 3].copy()], [twist[:3]]
        for o in offsets_m:
            r = T[:3, :3] @ np.asarray(o, dtype=float)
            pts.append(T[:3, 3] + r)
            blocks.append(twist[:3] - _skew(r) @ twist[3:])
        base = np.concatenate(blocks)  # (3(1+k), 42): frame-major, component-minor
        n = base.shape[0]
        rows = (base.reshape(n, 7, 6)[:, :, :, None] * feats[None, :, None, :]).reshape(n, -1)
        return np.array(pts), rows

    def position_and_rows(self, q: np.ndarray, payload: str, order: int) -> tuple[np.ndarray, np.ndarray]:
        """Nominal tool position (3,) and the regressor rows (3, 7*6*F) at ``q``."""
        pts, rows = self.points_and_rows(q, payload, order)
        return pts[0], rows


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def gec_regressor(model: NominalModel, log: PoseLog, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Stacked residuals measured - nominal, and the regressor (rows, P) of a pose log: three rows per pose
    for the tool point, and three more for each of targets 2 and 3 when the log has them."""
    r = _Regressor(model)
    offsets = TARGET_OFFSETS_M if log.targets_m is not None else ()
    dx, phi = [], []
    for i, (q, payload, xyz) in enumerate(zip(log.q_rad, log.payloads, log.xyz_m)):
        pts, rows = r.points_and_rows(q, payload, order, offsets)
        measured = xyz[None, :] if log.targets_m is None else np.concatenate([xyz[None, :], log.targets_m[i]])
        dx.append((measured - pts).ravel())
        phi.append(rows)
    return np.concatenate(dx), np.concatenate(phi)


def min_poses(order: int) -> int:
    """A floor on the pose count: three equations per pose for the identifiable parameters."""
    return {0: 12, 1: 30, 2: 60}[order]


@dataclass(frozen=True)
class FitReport:
    """Fit statistics carried in the calibration file (RMS of 3-D position errors, metres)."""

    order: int
    n_fit: int
    n_holdout: int
    n_parameters: int
    rank: int
    condition_number: float
    rms_fit_before_m: float
    rms_fit_after_m: float
    rms_holdout_before_m: float | None
    rms_holdout_after_m: float | None
    max_holdout_after_m: float | None
    targets: int = 1  # points sighted per pose: 1 (the tool point: position only) or 3 (position and orientation)


@dataclass(frozen=True)
class GECModel:
    """An identified generalized-error model; predicts real tool positions and corrects commands."""

    order: int
    coefficients: np.ndarray  # (7*6*F,) frame-major, component, feature
    report: FitReport
    model: NominalModel = field(default_factory=default_model, compare=False)
    created: str = ""
    provenance: Provenance = field(default_factory=lambda: Provenance("unknown"), compare=False)

    @property
    def corrects_orientation(self) -> bool:
        """Was the model fitted on orientation too (three targets per pose)? A position-only fit leaves the
        rotation parameters unidentified, so its orientation prediction means nothing and is not used."""
        return self.report.targets > 1

    def _contracted(self, q: np.ndarray, payload: str) -> tuple[np.ndarray, np.ndarray]:
        """The (6, 42) twist regressor at ``q`` and the 42 feature-weighted coefficients."""
        reg = self._regressor()
        twist, _ = reg.twist_rows(q)
        feats = gec_features(q, reg.gravity_knm(q, payload), self.order)  # (7, F)
        coef = self.__dict__.get("_coef3")
        if coef is None:
            coef = self.coefficients.reshape(7, 6, -1)
            object.__setattr__(self, "_coef3", coef)
        return twist, np.einsum("fck,fk->fc", coef, feats).ravel()

    def predict_error(self, q_rad: np.ndarray, payload: str) -> np.ndarray:
        """Predicted real-minus-nominal tool position [m] at resolver angles ``q_rad``.

        The same sum as ``rows @ coefficients`` (:meth:`_Regressor.points_and_rows`),
        contracted over the features first: the 3 x 42 kinematic regressor times
        the 42 feature-weighted coefficients (the per-tick path of the position layer).
        """
        twist, c = self._contracted(np.asarray(q_rad, dtype=float), payload)
        return twist[:3] @ c

    def predict_twist(self, q_rad: np.ndarray, payload: str) -> np.ndarray:
        """Predicted real-minus-nominal tool pose at ``q_rad``: position [m] and rotation vector [rad], base
        axes (real rotation = exp(w) . nominal). The rotation is zero for a position-only model."""
        twist, c = self._contracted(np.asarray(q_rad, dtype=float), payload)
        out = twist @ c
        if not self.corrects_orientation:
            out[3:] = 0.0
        return out

    def predict_position(self, q_rad: np.ndarray, payload: str) -> np.ndarray:
        p, rows = self._regressor().position_and_rows(np.asarray(q_rad, dtype=float), payload, self.order)
        return p + rows @ self.coefficients

    def predict_pose(self, nominal: np.ndarray, q_rad: np.ndarray, payload: str) -> np.ndarray:
        """The real tool pose (4x4) the model predicts for the nominal pose ``nominal`` at ``q_rad``."""
        return apply_twist(nominal, self.predict_twist(q_rad, payload))

    def _regressor(self) -> _Regressor:
        cache = self.__dict__.get("_reg_cache")
        if cache is None:
            cache = _Regressor(self.model)
            object.__setattr__(self, "_reg_cache", cache)
        return cache

    def corrected_joints(self, kin: Kinematics, target: np.ndarray, q_seed_rad: np.ndarray, payload: str,
                         iterations: int = 4) -> np.ndarray:
        """Resolver angles whose *predicted real* tool pose is the target (its orientation too, when the model
        corrects orientation)."""
        goal = np.asarray(target, dtype=float).copy()
        q = solve_ik(kin, goal, q_seed_rad).q_rad
        for _ in range(iterations):
            q = solve_ik(kin, apply_twist(goal, -self.predict_twist(q, payload)), q).q_rad
        return q

    # -- persistence -------------------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        feats = FEATURES[self.order]
        coeffs = self.coefficients.reshape(7, 6, len(feats))
        terms = [
            {"frame": FRAMES[f], "error": COMPONENTS[c], "feature": feats[k], "value": float(coeffs[f, c, k])}
            for f in range(7) for c in range(6) for k in range(len(feats)) if coeffs[f, c, k] != 0.0
        ]
        return {
            "format": CALIBRATION_FORMAT,
            "version": CALIBRATION_VERSION,
            "created": self.created,
            "provenance": self.provenance.to_json(),
            "nominal_model": self.model.name,
            "nominal_model_hash": _model_hash(self.model),
            "order": self.order,
            "features": list(feats),
            "fit": dict(self.report.__dict__),
            "terms": terms,
        }

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_json(), indent=1) + "\n")

    @classmethod
    def load(cls, path: str | Path, model: NominalModel | None = None) -> "GECModel":
        """Read a calibration file; anything malformed raises :class:`GECError` naming the file and the field."""
        model = model or default_model()
        raw = _read_json(path)
        if not isinstance(raw, dict) or raw.get("format") != CALIBRATION_FORMAT:
            raise GECError(f"{path}: not a GEC calibration file (format must be {CALIBRATION_FORMAT!r})")
        if raw.get("version") != CALIBRATION_VERSION:
            raise GECError(f"{path}: calibration version {_shown(raw.get('version'))}; this program reads version "
                           f"{CALIBRATION_VERSION}")
        if raw.get("nominal_model_hash") != _model_hash(model):
            raise GECError(f"{path}: calibrated against a different nominal model than the one loaded")
        order = raw.get("order")
        if isinstance(order, bool) or not isinstance(order, int) or order not in FEATURES:
            raise GECError(f"{path}: order must be 0, 1 or 2, got {_shown(order)}")
        feats = FEATURES[order]
        coeffs = np.zeros((7, 6, len(feats)))
        terms = raw.get("terms")
        if not isinstance(terms, list):
            raise GECError(f"{path}: terms must be a list of {{frame, error, feature, value}}, got {_shown(terms)}")
        for i, t in enumerate(terms):
            if not isinstance(t, dict):
                raise GECError(f"{path}: terms[{i}] must be an object with frame, error, feature and value, got "
                               f"{_shown(t)}")
            for key, names in (("frame", FRAMES), ("error", COMPONENTS), ("feature", feats)):
                if t.get(key) not in names:
                    raise GECError(f"{path}: terms[{i}].{key} must be one of {', '.join(names)}, got "
                                   f"{_shown(t.get(key))}")
            value = t.get("value")
            if not _finite(value):
                raise GECError(f"{path}: terms[{i}].value must be a finite number, got {_shown(value)}")
            coeffs[FRAMES.index(t["frame"]), COMPONENTS.index(t["error"]), feats.index(t["feature"])] = float(value)
        fit = raw.get("fit")
        if not isinstance(fit, dict):
            raise GECError(f"{path}: fit must be an object with {', '.join(_FIT_FIELDS)}, got {_shown(fit)}")
        odd = sorted(set(fit) - set(_FIT_FIELDS)) or sorted(_FIT_REQUIRED - set(fit))
        if odd:
            raise GECError(f"{path}: fit.{odd[0]}: {'unknown field' if odd[0] in fit else 'missing'} (fit has "
                           f"{', '.join(_FIT_FIELDS)})")
        for key, v in fit.items():
            kind = _FIT_FIELDS[key]
            ok = (v is None and kind == "optional") or (_finite(v) and (kind != "count" or isinstance(v, int)))
            if not ok or (key == "targets" and v not in (1, 3)):
                raise GECError(f"{path}: fit.{key} must be {_FIT_KINDS[kind] if key != 'targets' else '1 or 3'}, "
                               f"got {_shown(v)}")
        created = raw.get("created", "")
        if not isinstance(created, str):
            raise GECError(f"{path}: created must be a date text, got {_shown(created)}")
        try:
            provenance = Provenance.from_json(raw.get("provenance"), str(path))
        except ValueError as exc:
            raise GECError(str(exc)) from None
        return cls(order, coeffs.ravel(), FitReport(**fit), model, created, provenance)


#: FitReport's fields in a calibration file: a count (integer), a number, or a number or null
_FIT_FIELDS = {"order": "count", "n_fit": "count", "n_holdout": "count", "n_parameters": "count", "rank": "count",
               "condition_number": "number", "rms_fit_before_m": "number", "rms_fit_after_m": "number",
               "rms_holdout_before_m": "optional", "rms_holdout_after_m": "optional",
               "max_holdout_after_m": "optional", "targets": "count"}
_FIT_REQUIRED = set(_FIT_FIELDS) - {"targets"}  # files written before orientation fits have no targets
_FIT_KINDS = {"count": "an integer", "number": "a finite number", "optional": "a finite number or null"}


def _finite(v: Any) -> bool:
    """A JSON number (not a bool) that is finite, even one too large for a float."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


def _shown(v: Any, limit: int = 60) -> str:
    """``repr(v)``, cut short for an error message."""
    text = repr(v)
    return text if len(text) <= limit else text[:limit] + "..."


def _read_json(path: str | Path) -> Any:
    """The JSON document of a calibration file; any reason it cannot be read is a :class:`GECError`."""
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise GECError(f"cannot read calibration {str(path)!r}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise GECError(f"{path}: not JSON (not UTF-8 text: {exc.reason} at byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise GECError(f"{path}: not JSON ({exc.msg} at line {exc.lineno})") from None
    except RecursionError:
        raise GECError(f"{path}: not JSON (nested too deeply to read)") from None
    except ValueError as exc:  # a number of more than 4300 digits
        raise GECError(f"{path}: not JSON ({exc})") from None


def apply_twist(T: np.ndarray, twist: np.ndarray) -> np.ndarray:
    """``T`` (4x4) moved by ``twist`` = [dp (m), w (rad)] in base axes: position + dp, rotation exp(w) . R."""
    out = np.array(T, dtype=float)
    out[:3, 3] += twist[:3]
    if np.any(twist[3:]):
        out[:3, :3] = pin.exp3(np.asarray(twist[3:], dtype=float)) @ out[:3, :3]
    return out


def structural_rank(model: NominalModel, order: int, payloads: tuple[str, ...], rank_tol: float = 1e-6) -> int:
    """How many base parameters a rich position-only data set identifies: 240 random poses within
    the joint limits with the given payloads. A log whose rank falls short is rank-deficient."""
    rng = np.random.default_rng(12345)
    lo, hi = np.array(model.lower_rad), np.array(model.upper_rad)
    q = rng.uniform(lo, hi, size=(240, 6))
    names = tuple(payloads[i % len(payloads)] for i in range(240))
    probe = PoseLog(q, names, np.zeros((240, 3)))
    _, phi = gec_regressor(model, probe, order)
    return _base_columns(phi, rank_tol)[2]


def _base_columns(phi: np.ndarray, rank_tol: float) -> tuple[np.ndarray, np.ndarray, int]:
    """Column scaling, pivoted-QR column order and numerical rank of a regressor."""
    scale = np.linalg.norm(phi, axis=0)
    usable = scale > 1e-12 * max(float(scale.max()), 1e-300)
    phin = phi[:, usable] / scale[usable]
    _, r, piv = scipy.linalg.qr(phin, mode="economic", pivoting=True)
    diag = np.abs(np.diag(r))
    rank = int(np.sum(diag > rank_tol * diag[0])) if diag.size else 0
    return usable, piv, rank


def _check_geometric_rank(model: NominalModel, log: PoseLog, rank_tol: float) -> None:
    """Refuse a log that does not identify every geometric (order-0) base parameter.

    The polynomial terms of higher orders are reduced to what the data
    identify (the reported rank); the constant errors must all be identified.
    """
    _, phi0 = gec_regressor(model, log, 0)
    rank = _base_columns(phi0, rank_tol)[2]
    full = structural_rank(model, 0, tuple(sorted(set(log.payloads))), rank_tol)
    if rank < full:
        raise GECError(
            f"rank-deficient fit: these {len(log)} poses identify {rank} of the {full} geometric base parameters; "
            "measure poses that move every joint over a wide range"
        )


def _tool_point(residual: np.ndarray, log: PoseLog) -> np.ndarray:
    """The tool point's rows (N, 3) of a stacked residual (the targets' rows left out)."""
    per_pose = 1 if log.targets_m is None else 1 + log.targets_m.shape[1]
    return residual.reshape(len(log), per_pose, 3)[:, 0]


def _rms(points: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(points ** 2, axis=1))))


def fit_gec(log: PoseLog, order: int, *, holdout: PoseLog | None = None, model: NominalModel | None = None,
            rank_tol: float = 1e-4) -> GECModel:
    """Identify the order-``order`` model from ``log``; validate on ``holdout`` when given."""
    model = model or default_model()
    if order not in FEATURES:
        raise GECError(f"order must be 0, 1 or 2, got {order!r}")
    if len(log) < min_poses(order):
        raise GECError(f"{len(log)} poses are too few for an order-{order} model (at least {min_poses(order)})")
    _check_geometric_rank(model, log, rank_tol)
    dx, phi = gec_regressor(model, log, order)
    usable, piv, rank = _base_columns(phi, rank_tol)
    scale = np.linalg.norm(phi, axis=0)
    phin = phi[:, usable] / scale[usable]
    cols = piv[:rank]
    sub = phin[:, cols]
    sol, *_ = np.linalg.lstsq(sub, dx, rcond=None)
    cond = float(np.linalg.cond(sub))
    coef_u = np.zeros(phin.shape[1])
    coef_u[cols] = sol
    coef = np.zeros(phi.shape[1])
    coef[np.flatnonzero(usable)] = coef_u / scale[usable]
    if not np.all(np.isfinite(coef)) or cond > 1e10:
        raise GECError(f"the fit is rank-deficient beyond repair (condition number {cond:.3g})")
    before_h = after_h = max_h = None
    if holdout is not None and len(holdout):
        dxh, phih = gec_regressor(model, holdout, order)
        res_h = _tool_point(dxh - phih @ coef, holdout)
        before_h, after_h = _rms(_tool_point(dxh, holdout)), _rms(res_h)
        max_h = float(np.max(np.linalg.norm(res_h, axis=1)))
    report = FitReport(
        order=order,
        n_fit=len(log),
        n_holdout=len(holdout) if holdout is not None else 0,
        n_parameters=int(phi.shape[1]),
        rank=rank,
        condition_number=cond,
        rms_fit_before_m=_rms(_tool_point(dx, log)),
        rms_fit_after_m=_rms(_tool_point(dx - phi @ coef, log)),
        rms_holdout_before_m=before_h,
        rms_holdout_after_m=after_h,
        max_holdout_after_m=max_h,
        targets=1 if log.targets_m is None else 1 + int(log.targets_m.shape[1]),
    )
    created = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    source = log.source or "measured"
    return GECModel(order, coef, report, model, created, Provenance(source, log.detail or "pose log"))
