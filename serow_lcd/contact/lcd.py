"""The LCD contact source: a trained MLP on one foot's F/T and foot IMU (``lcd``; ``lcd-reduced`` = the
7-input model for point feet: vertical force and foot IMU).

For a :class:`Log`, the inputs of a foot at each of its F/T stamps are: the F/T wrench (``log.ft[foot]``),
and the foot IMU (``log.foot_imu[foot]``, linearly interpolated onto the F/T stamps) with gravity and bias
removed causally by :class:`serow_lcd.contact.features.StanceDebias` (running mean over stance samples).
Channels go into robot-independent units with the robot's weight and that foot's length, then
|x| / the model's training scale. ``step`` (streaming) and ``batch`` (vectorised) compute the same thing.
Set ``debias_imu=False`` when the foot IMU has gravity and bias already removed (the paper's CSVs).
``backend`` (``numpy`` | ``numba``, default :func:`serow_lcd.jit.resolve_backend`): the ``numba`` step is
one compiled call per sample (serow_lcd/contact/kernels.py) for models on raw channels, and its ``batch``
the same float64 forward pass over the whole log (the numpy batch runs in float32); models with derived
ratio features always run in numpy. It keeps its own per-foot state; ``reset()`` clears both.
``calibration=[walks]`` replaces the model's training scale by the per-feature max of calibration walks
of the same robot (Logs or log paths; labels unused). Temporal models (metadata ``window`` > 1) take the current and the previous window-1 samples of the foot;
before a foot has that many samples, its first sample is repeated.

What the log has decides the rest (:mod:`serow_lcd.contact.sensing`): ``foot_imu="auto"`` (default) uses a
foot's real IMU and the virtual foot IMU (:mod:`serow_lcd.contact.virtual_imu`, from the base IMU and the leg
kinematics) for a foot without one; ``"virtual"`` forces the virtual IMU, ``"real"`` refuses feet without an
IMU. With no ``model`` given, a log whose F/T carry the normal force only (Fx, Fy and the torques all exactly
zero) gets the default normal-force model; a given model that needs the missing channels is a one-line error
naming the model that fits.
"""
from __future__ import annotations

import numpy as np

from ..errors import ConfigError, LogError, SerowError
from ..jit import resolve_backend
from ..log import Log
from .base import ContactProbabilities, ContactSource, foot_samples
from .features import (
    REDUCED_FEATURES,
    RobotUnits,
    StanceDebias,
    per_dataset_scale,
    to_robot_units,
)
from .model import DEFAULT_MODEL, DEFAULT_REDUCED_MODEL, LcdModel, load_model
from .sensing import log_channels, model_for
from .virtual_imu import check_foot_imu_mode, has_foot_imu, with_foot_imu


class LcdSource(ContactSource):
    """P(stable) from a trained LCD model (numpy forward pass)."""

    needs_imu = True

    def __init__(self, robot=None, model: str | LcdModel | None = None, reduced: bool = False,
                 debias_imu: bool = True, stance_weight_fraction: float = 0.3, units: RobotUnits | None = None,
                 calibration=None, foot_imu: str = "auto", virtual_imu: dict | None = None,
                 backend: str | None = None):
        super().__init__(robot)
        self.name = "lcd-reduced" if reduced else "lcd"
        self.foot_imu = check_foot_imu_mode(foot_imu)
        self.virtual_imu = dict(virtual_imu or {})
        self.model_given = model is not None or calibration is not None
        self.reduced = bool(reduced)
        self.debias_imu = bool(debias_imu)
        self.stance_weight_fraction = float(stance_weight_fraction)
        self._units_override = units
        self.backend = resolve_backend(backend)
        self._set_model(model if isinstance(model, LcdModel) else
                        load_model(model or (DEFAULT_REDUCED_MODEL if reduced else DEFAULT_MODEL)))
        if calibration is not None:
            self.scale = self.calibrate(calibration)

    def _set_model(self, model: LcdModel) -> None:
        self.model = model
        if self.reduced and self.model.features != REDUCED_FEATURES:
            raise ConfigError(f"contact source 'lcd-reduced' needs a model with the features "
                              f"{' '.join(REDUCED_FEATURES)}; model '{self.model.name}' has "
                              f"{' '.join(self.model.features)}")
        self._units: dict = {}
        self._div: dict = {}
        self._debias: dict = {}
        self._raw = self.model.raw_features
        self._idx = self.model.feature_idx if self._raw else None
        self._full = bool(self._raw and np.array_equal(self._idx, np.arange(12)))
        self._x = np.empty(12)
        self._window = self.model.window
        self._win: dict = {}
        self.scale = self.model.scale
        self._kern = None
        if self.backend == "numba" and self._raw:  # the compiled forward pass, for this model
            from . import kernels

            self._kern, self._lcd_step = kernels, kernels.lcd_step
            self._lcd_observe, self._lcd_latest = kernels.lcd_observe, kernels.lcd_latest
            self._params = kernels.pack_model(self.model.W, self.model.b)
            self._dims = kernels.dims(self.model.W, self._window, self._idx, self.debias_imu)
        self._kst: dict = {}
        self._z: dict = {}

    def prepare(self, log: Log) -> Log:
        """The log as this source reads it: foot IMUs per ``foot_imu`` (virtual ones added where needed) and,
        when no model was given, the default model that fits its F/T (normal force only -> the reduced one)."""
        channels, why = log_channels(log)
        choice = model_for(channels, self.model if (self.model_given or self.reduced) else None, why)
        if choice != self.model.name:
            self._set_model(load_model(choice))
        if self.foot_imu == "real":
            lacking = [f for f in self.feet(log) if not has_foot_imu(log, f)]
            if lacking:
                raise LogError(f"log has no foot IMU stream for foot '{lacking[0]}' and the foot IMU mode is 'real': "
                               f"use foot IMU mode 'auto' or 'virtual' (a virtual foot IMU from the base IMU and the legs)")
        return with_foot_imu(log, self.robot, self.foot_imu, **self.virtual_imu)

    # ----- per-foot constants and state
    def units(self, foot: str) -> RobotUnits:
        if foot not in self._units:
            if self._units_override is not None:
                u = self._units_override
            else:
                if self.robot is None:
                    raise ConfigError("contact source 'lcd' needs a robot (its weight and foot length scale the "
                                      "F/T) or explicit units=RobotUnits(...)")
                feet = self.robot.config.feet
                if foot not in feet:
                    raise ConfigError(f"robot '{self.robot.config.name}' has no foot '{foot}' "
                                      f"(feet: {', '.join(feet)})")
                u = RobotUnits(float(self.robot.weight_n), float(feet[foot].length_m))
            self._units[foot] = u
            # one multiplier from raw SI channels straight to network inputs (derived ratios: robot units
            # first, then the features, then 1 / scale)
            self._div[foot] = (1.0 / (u.divisors()[self._idx] * self.scale) if self._raw
                               else (1.0 / u.divisors(), 1.0 / self.scale))
        return self._units[foot]

    def reset(self) -> None:
        super().reset()
        self._debias = {}
        self._win = {}
        self._kst = {}
        self._z = {}

    def _debiaser(self, foot: str) -> StanceDebias:
        d = self._debias.get(foot)
        if d is None:
            d = self._debias[foot] = StanceDebias(self.units(foot).weight_n, self.stance_weight_fraction)
        return d

    # ----- streaming
    def step(self, foot, t_ns, f_ft, tau_ft, accel_foot=None, omega_foot=None) -> float:
        if self._kern is not None:  # the compiled step, the foot's state made and the readings arrays
            st = self._kst.get(foot)
            if st is not None and (f_ft.__class__ is tau_ft.__class__ is accel_foot.__class__
                                   is omega_foot.__class__ is np.ndarray):
                return self._lcd_step(f_ft, tau_ft, accel_foot, omega_foot, st, self._params, self._dims)
            st, f_ft, tau_ft, accel_foot, omega_foot = self._compiled_args(foot, f_ft, tau_ft, accel_foot, omega_foot)
            return self._kern.lcd_step(f_ft, tau_ft, accel_foot, omega_foot, st, self._params, self._dims)
        return self.model.predict_one_scaled(self._input(foot, f_ft, tau_ft, accel_foot, omega_foot))

    def observe(self, foot, t_ns, f_ft, tau_ft, accel_foot=None, omega_foot=None) -> None:
        """:meth:`step` without the forward pass: the sample goes into the foot's state (debiasing, window) and
        :meth:`latest` computes P(stable) when it is read (``step`` = ``observe`` then ``latest``, the same bits)."""
        if self._kern is not None:
            st = self._kst.get(foot)
            if st is None or not (f_ft.__class__ is tau_ft.__class__ is accel_foot.__class__
                                  is omega_foot.__class__ is np.ndarray):
                st, f_ft, tau_ft, accel_foot, omega_foot = self._compiled_args(foot, f_ft, tau_ft, accel_foot,
                                                                               omega_foot)
            self._lcd_observe(f_ft, tau_ft, accel_foot, omega_foot, st, self._dims)
            return
        self._z[foot] = self._input(foot, f_ft, tau_ft, accel_foot, omega_foot)

    def latest(self, foot) -> float:
        """P(stable) of the latest sample of ``foot`` given to :meth:`observe` or :meth:`step` (1.0 before any)."""
        if self._kern is not None:
            st = self._kst.get(foot)
            return 1.0 if st is None else self._lcd_latest(st, self._params, self._dims)  # (made at a first sample)
        z = self._z.get(foot)
        return 1.0 if z is None else self.model.predict_one_scaled(z)

    def _compiled_args(self, foot, f_ft, tau_ft, accel_foot, omega_foot):
        """The compiled step's per-foot state (made on first use) and the readings as float64 arrays."""
        if accel_foot is None or omega_foot is None:
            raise SerowError(f"contact source '{self.name}' needs the foot IMU (accel_foot, omega_foot) of "
                             f"foot '{foot}'")
        st = self._kst.get(foot)
        if st is None:
            st = self._kst[foot] = self._kern.foot_state(
                self.stance_weight_fraction * self.units(foot).weight_n, self._div[foot], self._window,
                float(StanceDebias._A0[2]))
        if not (f_ft.__class__ is tau_ft.__class__ is accel_foot.__class__ is omega_foot.__class__ is np.ndarray):
            f_ft, tau_ft, accel_foot, omega_foot = (np.asarray(v, dtype=np.float64)
                                                    for v in (f_ft, tau_ft, accel_foot, omega_foot))
        return st, f_ft, tau_ft, accel_foot, omega_foot

    def _input(self, foot, f_ft, tau_ft, accel_foot, omega_foot) -> np.ndarray:
        """The numpy step's network input of one sample (the foot's debias state and window updated)."""
        if accel_foot is None or omega_foot is None:
            raise SerowError(f"contact source '{self.name}' needs the foot IMU (accel_foot, omega_foot) of "
                             f"foot '{foot}'")
        if foot not in self._div:
            self.units(foot)
        x = self._x
        x[0:3] = f_ft
        x[3:6] = tau_ft
        if self.debias_imu:
            d = self._debias.get(foot) or self._debiaser(foot)
            d.step_into(x[2], accel_foot, omega_foot, x[6:9], x[9:12])
        else:
            x[6:9] = accel_foot
            x[9:12] = omega_foot
        if self._raw:
            z = np.abs(x) if self._full else np.abs(x[self._idx])
            z *= self._div[foot]
        else:
            to_units, inv_scale = self._div[foot]
            z = np.abs(self.model.feature_values((x * to_units)[None, :])[0])
            z *= inv_scale
        if self._window > 1:                 # temporal model: [z_t, z_t-1, ...], the first sample repeated
            buf = self._win.get(foot)
            d = z.size
            if buf is None:
                buf = self._win[foot] = np.tile(z, self._window)
            else:
                buf[d:] = buf[:-d].copy()
                buf[:d] = z
            z = buf
        return z

    # ----- vectorised batch
    def channels(self, log: Log, foot: str) -> tuple[np.ndarray, np.ndarray]:
        """(t_ns (N,), X (N,12) raw SI channels with the foot IMU debiased) of one foot of a log (prepared
        with :meth:`prepare`: foot IMUs real or virtual)."""
        s = foot_samples(log, foot, need_imu=True)
        if self.debias_imu:
            a, w = self._debiaser(foot).batch(s.f_ft[:, 2], s.accel_foot, s.omega_foot)
        else:
            a, w = s.accel_foot, s.omega_foot
        return s.t_ns, np.column_stack([s.f_ft, s.tau_ft, a, w])

    def predict_channels(self, X: np.ndarray, foot: str) -> np.ndarray:
        """(N,12) raw SI channels of ``foot`` -> (N,) P(stable) (numba back end: the compiled float64 forward
        pass of the step, :func:`serow_lcd.contact.kernels.forward_batch`; numpy: the float32 batch)."""
        if self._kern is not None:
            Z = np.ascontiguousarray(self.model.inputs(to_robot_units(X, self.units(foot)), self.scale),
                                     dtype=np.float64)
            out = np.empty(len(Z))
            self._kern.forward_batch(Z, self._params, self._dims, out)
            return out
        return self.model.predict_units(to_robot_units(X, self.units(foot)), scale=self.scale)

    def calibrate(self, walks) -> np.ndarray:
        """Per-robot calibration: the per-feature max |x| (robot units, 3-sigma inliers) over calibration
        walks of this robot -- Logs or log paths, labels unused -- replaces the model's training scale (the
        paper's per-dataset scaling without looking at the data being classified)."""
        from .datasets import log_streams

        chans = []
        for w in walks if isinstance(walks, (list, tuple)) else [walks]:
            if isinstance(w, Log):
                w = with_foot_imu(w, self.robot, self.foot_imu, **self.virtual_imu)
                saved = self._debias
                self._debias = {}
                for foot in self.feet(w):
                    _, X = self.channels(w, foot)
                    chans.append(to_robot_units(X, self.units(foot)))
                self._debias = saved
            else:
                if self.robot is None:
                    raise ConfigError("calibration from a log file needs the robot")
                chans += [st.X_units for st in log_streams(w, self.robot, foot_imu=self.foot_imu)]
        if not chans:
            raise SerowError("lcd calibration: no calibration data")
        self._div = {}
        self._units = {}
        self._kst = {}
        return per_dataset_scale(self.model.feature_values(np.vstack(chans)))

    def batch(self, log: Log) -> ContactProbabilities:
        self.reset()
        log = self.prepare(log)
        t_out, p_out = {}, {}
        for foot in self.feet(log):
            t, X = self.channels(log, foot)
            t_out[foot], p_out[foot] = t, self.predict_channels(X, foot)
        return ContactProbabilities(t_out, p_out, source=self.name)
