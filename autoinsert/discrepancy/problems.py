"""What the model predicts for each logged row, and how the prediction moves with each candidate effect.

A *problem* holds one log (pose or wrench) and the model it is compared with.
Its :meth:`predict` is exact: the effects are built into the model
(:func:`~autoinsert.discrepancy.overlay.apply_to_model`) and into the readings
(:class:`~autoinsert.discrepancy.overlay.ReadingCorrections`), and pinocchio
does the kinematics. The columns of the linearized problem are derivatives
of that prediction (forward differences), so the candidate effects and the
exact model can never disagree about what an effect does.

The noise model is the one the logged sensors imply: for pose logs the
theodolite (sigma per axis) plus the resolvers' quantization (one count,
uniform) carried to the tool point by the position Jacobian; for wrench logs
the thesis Table 2 sigma / 10 per channel (each row is the mean of 100
readings) plus the same resolver quantization carried to the wrench through
the sensor's orientation. Each row gets its covariance and a whitening matrix.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
import pinocchio as pin

from ..measurement_logs import PoseLog, WrenchLog
from ..robot.kinematics import Kinematics
from ..robot.model import NominalModel
from .overlay import AXES, CHANNELS, NO_WHERE, PITCH_GROUP, apply_to_model, reading_corrections

__all__ = ["Key", "PoseProblem", "WrenchProblem", "make_problem", "FD_STEP", "PLAUSIBLE"]

Key = tuple  # (id, where, payload)

# forward-difference steps and "plausible sizes" (for observability) per effect id
FD_STEP = {
    "joint_offset": 1e-6, "joint_offset_sum": 1e-6, "base_tilt": 1e-6, "sensor_rotation": 1e-6,
    "link_length": 1e-6, "tool_offset": 1e-6, "payload_com": 1e-6,
    "joint_compliance": 1e-9, "payload_mass": 1e-4, "sensor_bias": 1.0,
    # diagnostic (out-of-vocabulary) directions
    "cyclic_error": 1e-6, "joint_scale": 1e-6, "channel_gain": 1e-6,
}
PLAUSIBLE = {
    "joint_offset": 1e-2, "joint_offset_sum": 1e-2, "base_tilt": 1e-2, "sensor_rotation": 1e-2,
    "link_length": 1e-2, "tool_offset": 1e-2, "payload_com": 1e-2,
    "joint_compliance": 1e-5, "payload_mass": 1.0, "sensor_bias": 1.0,
}
_GEOMETRIC = ("link_length", "base_tilt", "tool_offset")
_PAYLOAD = ("payload_mass", "payload_com")


def _geo_key(params: dict) -> tuple:
    return tuple(sorted((k, v) for k, v in params.items() if k[0] in _GEOMETRIC and v != 0.0))


class _Problem:
    kind = ""
    d = 0
    channel_names: tuple[str, ...] = ()

    def __init__(self, log: PoseLog | WrenchLog, nominal: NominalModel) -> None:
        self.log = log
        self.nominal = nominal
        self.q = np.asarray(log.q_rad, dtype=float)
        self.payloads = tuple(log.payloads)
        self.n = len(log)
        self.step = nominal.resolver_step_rad
        self._kin_cache: dict[tuple, Kinematics] = {}
        self._fk_cache: dict[tuple, Any] = {}
        # nominal gravity holding torque with the logged payload (the spec's tau_g for joint_compliance)
        self.tau_g = np.empty((self.n, 6))
        for name in sorted(set(self.payloads)):
            kin = Kinematics(nominal, name)
            for i in np.flatnonzero(np.array(self.payloads) == name):
                self.tau_g[i] = kin.gravity_torque(self.q[i])
        self._whiten: np.ndarray | None = None
        self._cov: np.ndarray | None = None
        # Resolver quantization is noise only if the readings are whole resolver counts (spec: 12-bit);
        # angles logged off that grid were read more finely and carry no quantization error.
        counts = self.q / self.step
        self.on_grid_share = float(np.mean(np.abs(counts - np.round(counts)) < 1e-4))
        self.quantized = self.on_grid_share >= 0.95

    # -- model plumbing ------------------------------------------------------------------
    def kinematics(self, params: dict) -> Kinematics:
        gk = _geo_key(params)
        kin = self._kin_cache.get(gk)
        if kin is None:
            if len(self._kin_cache) > 64:
                self._kin_cache.clear()
            kin = Kinematics(apply_to_model(self.nominal, dict(gk)) if gk else self.nominal)
            self._kin_cache[gk] = kin
        return kin

    def true_angles(self, params: dict) -> np.ndarray:
        return reading_corrections(params).true_angles(self.q, self.tau_g)

    def _cached_kinematics(self, params: dict, compute: Any) -> Any:
        """``compute(kin, true_angles)`` for these parameters, memoised on the geometry and the true angles
        (a least-squares fit asks for the same forward kinematics many times)."""
        kin = self.kinematics(params)
        qt = self.true_angles(params)
        key = (_geo_key(params), qt.tobytes())
        hit = self._fk_cache.get(key)
        if hit is not None:
            return hit
        out = compute(kin, qt)
        if len(self._fk_cache) > 256:
            self._fk_cache.clear()
        self._fk_cache[key] = out
        return out

    def measured(self) -> np.ndarray:
        raise NotImplementedError

    def predict(self, params: dict) -> np.ndarray:
        raise NotImplementedError

    def residual(self, params: dict) -> np.ndarray:
        return self.measured() - self.predict(params)

    def columns(self, params: dict, keys: Sequence[Key]) -> np.ndarray:
        """(N, d, K) derivative of the prediction with respect to each effect value (forward differences)."""
        base = self.predict(params)
        out = np.empty((self.n, self.d, len(keys)))
        for c, key in enumerate(keys):
            h = FD_STEP[key[0]]
            p = dict(params)
            p[key] = p.get(key, 0.0) + h
            out[:, :, c] = (self.predict(p) - base) / h
        return out

    # -- noise -----------------------------------------------------------------------------
    def joint_columns(self, params: dict) -> np.ndarray:
        """(N, d, 6) derivative of the prediction with respect to each joint angle."""
        return self.columns(params, [("joint_offset", j, None) for j in range(1, 7)])

    def sensor_variance(self) -> np.ndarray:
        raise NotImplementedError

    def covariance(self, params: dict) -> np.ndarray:
        """(N, d, d) measurement covariance per row: sensor noise plus resolver quantization."""
        if self._cov is None:
            J = self.joint_columns(params)
            self.joint_jacobian = J
            quant = self.step**2 / 12.0 if self.quantized else 0.0
            cov = np.einsum("nik,njk->nij", J, J) * quant
            cov += np.diag(self.sensor_variance())[None]
            self._cov = cov
        return self._cov

    def whiteners(self, params: dict) -> np.ndarray:
        """(N, d, d) matrices W with W r ~ N(0, I) for a row residual r under the noise model."""
        if self._whiten is None:
            L = np.linalg.cholesky(self.covariance(params))
            self._whiten = np.linalg.inv(L)
        return self._whiten

    def scale(self) -> np.ndarray:
        """Per-channel unit used for reporting: metres for pose logs, sigma for wrench logs."""
        raise NotImplementedError

    # -- candidates --------------------------------------------------------------------------
    def candidates(self) -> list[Key]:
        raise NotImplementedError

    def diagnostics(self, params: dict) -> list[tuple[str, str, np.ndarray]]:
        """Out-of-vocabulary directions (id, where, (N, d) column) used only to describe what is left."""
        return []

    def pattern_groups(self, params: dict) -> list[tuple[str, str, np.ndarray]]:
        """Generic smooth patterns (name, user label, (N, d, m) columns) for the lack-of-fit test.

        A residual that follows any of them is structure, not noise: sin and cos
        of every joint angle on every channel, a constant per payload on every
        channel, and kind-specific ones.
        """
        out = []
        eye = np.eye(self.d)
        for j in range(6):
            q = self.q[:, j]
            if np.ptp(q) < 1e-6:
                continue
            basis = np.stack([np.sin(q), np.cos(q)], axis=1)  # (N, 2)
            cols = np.einsum("nb,dk->ndkb", basis, eye).reshape(self.n, self.d, -1)
            out.append((f"q{j + 1}", f"sin and cos of q{j + 1}", cols))
        t = np.linspace(-1.0, 1.0, self.n)  # row order: a drift along the log (temperature, time)
        basis = np.stack([t, t * t - np.mean(t * t)], axis=1)
        out.append(("row_order", "the row order of the log (a drift over time)",
                    np.einsum("nb,dk->ndkb", basis, eye).reshape(self.n, self.d, -1)))
        names = sorted(set(self.payloads))
        if len(names) > 1:
            dummies = np.stack([np.array(self.payloads) == nm for nm in names], axis=1).astype(float)
            cols = np.einsum("nb,dk->ndkb", dummies, eye).reshape(self.n, self.d, -1)
            out.append(("payload", "a constant per payload", cols))
        return out


class PoseProblem(_Problem):
    """A pose log: the theodolite-measured tool point against the model's forward kinematics."""

    kind = "pose"
    d = 3
    channel_names = AXES

    def __init__(self, log: PoseLog, nominal: NominalModel) -> None:
        super().__init__(log, nominal)
        self.xyz = np.asarray(log.xyz_m, dtype=float)

    def measured(self) -> np.ndarray:
        return self.xyz

    def _fk(self, params: dict) -> np.ndarray:
        return self._cached_kinematics(params, self._tool_points)

    def _tool_points(self, kin: Any, qt: np.ndarray) -> np.ndarray:
        m, d = kin.pin_model, kin.data
        fid = kin.frame_id("tool")
        out = np.empty((self.n, 3))
        for i in range(self.n):
            pin.forwardKinematics(m, d, qt[i])
            out[i] = pin.updateFramePlacement(m, d, fid).translation
        return out

    def predict(self, params: dict) -> np.ndarray:
        return self._fk(params)

    def sensor_variance(self) -> np.ndarray:
        return np.full(3, self.nominal.theodolite_stddev_m**2)

    def scale(self) -> np.ndarray:
        return np.ones(3)

    def candidates(self) -> list[Key]:
        c: list[Key] = [("joint_offset", j, None) for j in range(1, 7)]
        c += [("link_length", j, None) for j in range(2, 7)]
        c += [("joint_compliance", j, None) for j in (2, 3, 4)]
        c += [("base_tilt", a, None) for a in ("x", "y")]
        c += [("tool_offset", a, None) for a in AXES]
        return c

    def diagnostics(self, params: dict) -> list[tuple[str, str, np.ndarray]]:
        J = self.joint_columns(params)
        q = self.true_angles(params)
        out = []
        for j in range(6):
            # reading = true + A sin(true)  ->  true = reading - A sin(reading)
            out.append(("cyclic_error", f"{j + 1}", -J[:, :, j] * np.sin(q[:, j])[:, None]))
            out.append(("cyclic_error_cos", f"{j + 1}", -J[:, :, j] * np.cos(q[:, j])[:, None]))
            out.append(("joint_scale", f"{j + 1}", J[:, :, j] * q[:, j][:, None]))
        return out

    def pattern_groups(self, params: dict) -> list[tuple[str, str, np.ndarray]]:
        out = super().pattern_groups(params)
        p = self.predict(params)
        cols = np.einsum("ni,dk->ndki", p, np.eye(3)).reshape(self.n, 3, 9)
        out.append(("position", "the tool position (a scale or rotation of the measuring frame)", cols))
        return out


class WrenchProblem(_Problem):
    """A wrench log: the zeroed wrist-sensor wrench against F = R^T m g, tau = r x F."""

    kind = "wrench"
    d = 6
    channel_names = CHANNELS

    def __init__(self, log: WrenchLog, nominal: NominalModel) -> None:
        super().__init__(log, nominal)
        self.wrench = np.asarray(log.wrench, dtype=float)
        self.sigma = np.asarray(nominal.wrist_noise.stddev, dtype=float) / 10.0
        self._pay_idx = {n: np.flatnonzero(np.array(self.payloads) == n) for n in sorted(set(self.payloads))}
        self.gravity = np.asarray(nominal.gravity_m_s2, dtype=float)

    def measured(self) -> np.ndarray:
        return self.wrench

    def _frames(self, params: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return self._cached_kinematics(params, self._sensor_and_tool_frames)

    def _sensor_and_tool_frames(self, kin: Any, qt: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        m, d = kin.pin_model, kin.data
        fs, ft = kin.frame_id("wrist_sensor"), kin.frame_id("tool")
        Rs, ps, Rt, pt = (np.empty((self.n, 3, 3)), np.empty((self.n, 3)), np.empty((self.n, 3, 3)), np.empty((self.n, 3)))
        for i in range(self.n):
            pin.forwardKinematics(m, d, qt[i])
            s = pin.updateFramePlacement(m, d, fs)
            Rs[i], ps[i] = s.rotation, s.translation
            t = pin.updateFramePlacement(m, d, ft)
            Rt[i], pt[i] = t.rotation, t.translation
        return Rs, ps, Rt, pt

    def predict(self, params: dict) -> np.ndarray:
        Rs, ps, Rt, pt = self._frames(params)
        pay = {k: v for k, v in params.items() if k[0] in _PAYLOAD and v != 0.0}
        specs = apply_to_model(self.nominal, pay).payloads if pay else self.nominal.payloads
        mass = np.empty(self.n)
        com = np.empty((self.n, 3))
        for name, idx in self._pay_idx.items():
            s = specs[name]
            mass[idx] = s.mass_kg
            com[idx] = s.com_in_tool_m
        F_b = mass[:, None] * self.gravity[None, :]
        c_b = pt + np.einsum("nij,nj->ni", Rt, com)
        tau_b = np.cross(c_b - ps, F_b)
        F_s = np.einsum("nji,nj->ni", Rs, F_b)
        tau_s = np.einsum("nji,nj->ni", Rs, tau_b)
        return reading_corrections(params).sensor_wrench(np.concatenate([F_s, tau_s], axis=1))

    def sensor_variance(self) -> np.ndarray:
        return self.sigma**2

    def scale(self) -> np.ndarray:
        return self.sigma

    def candidates(self) -> list[Key]:
        c: list[Key] = [("sensor_bias", ch, None) for ch in CHANNELS]
        for name in self._pay_idx:
            c.append(("payload_mass", NO_WHERE, name))
            c += [("payload_com", a, name) for a in AXES]
        c += [("sensor_rotation", a, None) for a in AXES]
        # the arm's orientation errors, as a wrench log sees them (gravity direction in the sensor)
        c += [("joint_offset_sum", PITCH_GROUP, None), ("joint_offset", 5, None), ("joint_offset", 6, None)]
        c += [("base_tilt", a, None) for a in ("x", "y")]
        return c

    def diagnostics(self, params: dict) -> list[tuple[str, str, np.ndarray]]:
        w = self.predict(params) - reading_corrections(params).sensor_bias
        out = []
        for k, ch in enumerate(CHANNELS):
            col = np.zeros((self.n, 6))
            col[:, k] = w[:, k]
            out.append(("channel_gain", ch, col))
        return out

    def pattern_groups(self, params: dict) -> list[tuple[str, str, np.ndarray]]:
        out = super().pattern_groups(params)
        g = self.gravity_in_sensor(params)
        out.append(("gravity_direction", "the direction of gravity in the sensor",
                    np.einsum("ni,dk->ndki", g, np.eye(6)).reshape(self.n, 6, 18)))
        w = self.predict(params) - reading_corrections(params).sensor_bias
        out.append(("reading", "the channel's own reading (a gain error)",
                    np.einsum("nd,dk->ndk", w, np.eye(6))))
        out.append(("cross_talk", "the other channels' readings (cross-talk)",
                    np.einsum("ni,dk->ndki", w, np.eye(6)).reshape(self.n, 6, 36)))
        return out

    def gravity_in_sensor(self, params: dict) -> np.ndarray:
        """(N, 3) unit gravity direction in sensor axes (for locating disagreement)."""
        Rs = self._frames(params)[0]
        g = self.gravity / np.linalg.norm(self.gravity)
        return np.einsum("nji,j->ni", Rs, g)


def make_problem(log: PoseLog | WrenchLog, nominal: NominalModel) -> _Problem:
    return PoseProblem(log, nominal) if isinstance(log, PoseLog) else WrenchProblem(log, nominal)

