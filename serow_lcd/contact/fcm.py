"""Fuzzy c-means contact detector (the paper's unsupervised baseline, after Rotella et al.).

Two clusters (stable, unstable) over one foot's 12 channels as |x| / ``scale`` in robot units (forces over
the weight, torques over weight x foot length, acceleration over g, angular velocity in rad/s by default).
Fuzziness m = 1.2. The centres start from a physical prior (stable: vertical force at half the weight,
everything else 0; unstable: all 0) and are refined online in batches of 20 samples: after every 20
samples, a few weighted FCM iterations run over those samples plus the current centres (each carrying the
membership mass it has accumulated, capped at ``memory`` samples so the clusters follow the gait).
Each sample's P(stable) is its membership of the cluster with the larger vertical force, against the
centres current at that sample (causal). ``batch`` processes the same 20-sample blocks vectorised and
equals the streaming loop.
"""
from __future__ import annotations

import numpy as np

from ..errors import ConfigError, SerowError
from ..log import Log
from .base import ContactProbabilities, ContactSource, foot_samples
from .features import GRAVITY_M_S2, RobotUnits, StanceDebias

FUZZINESS = 1.2
BATCH = 20
NATURAL_SCALE = np.array([1, 1, 1, 1, 1, 1, GRAVITY_M_S2, GRAVITY_M_S2, GRAVITY_M_S2, 1, 1, 1], dtype=np.float64)
_FZ = 2


def memberships(Z: np.ndarray, V: np.ndarray, m: float = FUZZINESS) -> np.ndarray:
    """(N, c) fuzzy memberships of the rows of Z to the centres V (c, d)."""
    d2 = ((Z[:, None, :] - V[None, :, :]) ** 2).sum(axis=2)
    d2 = np.maximum(d2, 1e-300)
    e = 1.0 / (m - 1.0)
    # u_ik = 1 / sum_j (d_ik / d_jk)^(2/(m-1)), computed in logs for m close to 1
    lg = -e * np.log(d2)
    lg -= lg.max(axis=1, keepdims=True)
    u = np.exp(lg)
    return u / u.sum(axis=1, keepdims=True)


class FcmState:
    def __init__(self, V0: np.ndarray, w0: float):
        self.V = V0.copy()
        self.w = np.full(V0.shape[0], w0)
        self.buf: list = []


class FcmSource(ContactSource):
    """Online fuzzy c-means P(stable); see the module docstring."""

    name = "fcm"
    needs_imu = True

    def __init__(self, robot=None, scale=None, fuzziness: float = FUZZINESS, batch_size: int = BATCH,
                 iterations: int = 5, memory: float = 200.0, debias_imu: bool = True,
                 units: RobotUnits | None = None, stance_weight_fraction: float = 0.3):
        super().__init__(robot)
        if fuzziness <= 1.0:
            raise ConfigError(f"fcm: fuzziness must be > 1, got {fuzziness}")
        self.m = float(fuzziness)
        self.batch_size = int(batch_size)
        self.iterations = int(iterations)
        self.memory = float(memory)
        self.scale = NATURAL_SCALE.copy() if scale is None else np.asarray(scale, dtype=np.float64).reshape(12)
        self.debias_imu = bool(debias_imu)
        self.stance_weight_fraction = stance_weight_fraction
        self._units_override = units
        self._state: dict = {}
        self._debias: dict = {}

    def units(self, foot: str) -> RobotUnits:
        if self._units_override is not None:
            return self._units_override
        if self.robot is None:
            raise ConfigError("contact source 'fcm' needs a robot (weight and foot length) or units=RobotUnits(...)")
        feet = self.robot.config.feet
        if foot not in feet:
            raise ConfigError(f"robot '{self.robot.config.name}' has no foot '{foot}'")
        return RobotUnits(float(self.robot.weight_n), float(feet[foot].length_m))

    def reset(self) -> None:
        super().reset()
        self._state = {}
        self._debias = {}

    def _prior(self) -> np.ndarray:
        V = np.zeros((2, 12))
        V[0, _FZ] = 0.5 / self.scale[_FZ]
        return V

    def _st(self, foot) -> FcmState:
        s = self._state.get(foot)
        if s is None:
            s = self._state[foot] = FcmState(self._prior(), w0=float(self.batch_size))
        return s

    def _p(self, Z: np.ndarray, st: FcmState) -> np.ndarray:
        u = memberships(Z, st.V, self.m)
        k = int(np.argmax(st.V[:, _FZ]))
        return u[:, k]

    def _update(self, Zb: np.ndarray, st: FcmState) -> None:
        """Weighted FCM over the block's samples (weight 1) and the current centres (their mass)."""
        P = np.vstack([Zb, st.V])
        wts = np.concatenate([np.ones(len(Zb)), st.w])
        V = st.V.copy()
        for _ in range(self.iterations):
            u = memberships(P, V, self.m) ** self.m * wts[:, None]
            V = (u.T @ P) / np.maximum(u.sum(axis=0), 1e-12)[:, None]
        mass = memberships(P, V, self.m) * wts[:, None]
        st.V = V
        st.w = np.minimum(mass.sum(axis=0), self.memory)

    def _z(self, X: np.ndarray, foot: str) -> np.ndarray:
        u = self.units(foot)
        return np.abs(X / u.divisors()) / self.scale

    def step(self, foot, t_ns, f_ft, tau_ft, accel_foot=None, omega_foot=None) -> float:
        if accel_foot is None or omega_foot is None:
            raise SerowError(f"contact source 'fcm' needs the foot IMU (accel_foot, omega_foot) of foot '{foot}'")
        a, w = np.asarray(accel_foot, float), np.asarray(omega_foot, float)
        if self.debias_imu:
            d = self._debias.get(foot) or self._debias.setdefault(
                foot, StanceDebias(self.units(foot).weight_n, self.stance_weight_fraction))
            a, w = d.step(float(f_ft[2]), a, w)
        z = self._z(np.concatenate([f_ft, tau_ft, a, w])[None, :], foot)
        st = self._st(foot)
        p = float(self._p(z, st)[0])
        st.buf.append(z[0])
        if len(st.buf) == self.batch_size:
            self._update(np.asarray(st.buf), st)
            st.buf = []
        return p

    def predict_channels(self, X: np.ndarray, foot: str) -> np.ndarray:
        """(N,12) raw SI channels (IMU already debiased) of one continuous stream -> (N,) P(stable),
        continuing this foot's state."""
        Z = self._z(np.asarray(X, dtype=np.float64), foot)
        st = self._st(foot)
        out = np.empty(len(Z))
        i = 0
        if st.buf:                                   # finish a block started by step()
            k = min(self.batch_size - len(st.buf), len(Z))
            out[:k] = self._p(Z[:k], st)
            st.buf.extend(Z[:k])
            i = k
            if len(st.buf) == self.batch_size:
                self._update(np.asarray(st.buf), st)
                st.buf = []
        while i < len(Z):
            j = min(i + self.batch_size, len(Z))
            out[i:j] = self._p(Z[i:j], st)
            if j - i == self.batch_size:
                self._update(Z[i:j], st)
            else:
                st.buf = list(Z[i:j])
            i = j
        return out

    def batch(self, log: Log) -> ContactProbabilities:
        self.reset()
        t_out, p_out = {}, {}
        for foot in self.feet(log):
            s = foot_samples(log, foot, need_imu=True)
            a, w = s.accel_foot, s.omega_foot
            if self.debias_imu:
                d = self._debias.setdefault(foot, StanceDebias(self.units(foot).weight_n, self.stance_weight_fraction))
                a, w = d.batch(s.f_ft[:, 2], a, w)
            t_out[foot] = s.t_ns
            p_out[foot] = self.predict_channels(np.column_stack([s.f_ft, s.tau_ft, a, w]), foot)
        return ContactProbabilities(t_out, p_out, source=self.name)
