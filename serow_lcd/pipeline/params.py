"""Parameter overlays: estimator noise values and options from a YAML file (``run --params tuned.yaml``).

An overlay is a flat mapping; each key is one of

* a :class:`serow_lcd.estimation.models.NoiseParams` field (SI units in the name, e.g.
  ``contact_position_rw_m_sqrt_s``, ``encoder_noise_rad``, ``p_min``): an absolute value that replaces the
  robot config's value for every estimator;
* ``imu_noise_inflation``: the factor on the robot config's IMU white-noise densities (default 3);
* an estimator option (``gate``, ``kin_update_hz``, ``rate_hz``, ``robust``, ``lag_s``...): passed to the
  estimators that take it and ignored by the others (``gate: off`` turns the EKF's slip gate off);

plus an optional ``meta`` mapping (free text: how the values were made; not used). ``serow-lcd tune`` writes
this format. Every problem is a one-line :class:`serow_lcd.errors.ConfigError` naming the file and the key.
"""
from __future__ import annotations

import dataclasses
import difflib
import math
from pathlib import Path

import yaml

from ..errors import ConfigError
from ..estimation.base import ESTIMATOR_MODULES, get_estimator
from ..estimation.models import NoiseParams
from ..options import known_options

NOISE_FIELDS = tuple(f.name for f in dataclasses.fields(NoiseParams))
SCALE_FIELDS = ("imu_noise_inflation",)
# constructor arguments that are not tunable values (the overlay sets noise through its own keys)
_NOT_OPTIONS = {"weighting", "noise", "options"}
_OFF = {False, None, "off", "none", "None"}


def estimator_option_names(estimators=None) -> dict:
    """``{option: [estimators taking it]}`` over ``estimators`` (default: every registered back end that is
    installed)."""
    names = {}
    for e in estimators or sorted(ESTIMATOR_MODULES):
        try:
            cls = get_estimator(e)
        except ConfigError:
            continue
        for o in known_options(cls):
            if o not in _NOT_OPTIONS:
                names.setdefault(o, []).append(e)
    return names


def _number(value, where: str, key: str, low: float = 0.0, high: float = math.inf, open_high=True) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where}: {key} must be a number, got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v > low and (v < high if open_high else v <= high)):
        bound = f"in ({low:g}, {high:g}{')' if open_high else ']'}" if math.isfinite(high) else f"> {low:g}"
        raise ConfigError(f"{where}: {key} must be {bound}, got {value!r}")
    return v


def validate_params(params, where: str, estimators=None) -> dict:
    """The overlay ``params`` (a mapping) checked and normalised: noise values positive and finite, ``p_min``
    in (0, 1), option names known to one of ``estimators`` (default: any back end). ``where`` names the file
    (or spec field) in the errors. Returns a new dict without ``meta``, keys sorted."""
    if params is None:
        return {}
    if not isinstance(params, dict):
        raise ConfigError(f"{where}: parameters must be a mapping of name: value, got {type(params).__name__}")
    options = estimator_option_names(estimators)
    out = {}
    for key in sorted(params, key=str):
        value = params[key]
        if key == "meta":
            continue
        if not isinstance(key, str):
            raise ConfigError(f"{where}: parameter names must be strings, got {key!r}")
        if key == "p_min":
            out[key] = _number(value, where, key, 0.0, 1.0)
        elif key in NOISE_FIELDS or key in SCALE_FIELDS:
            out[key] = _number(value, where, key)
        elif key in options:
            if key == "gate" and value in _OFF:
                value = None
            elif isinstance(value, float) and not math.isfinite(value):
                raise ConfigError(f"{where}: {key} must be finite, got {value!r}")
            out[key] = value
        else:
            known = list(NOISE_FIELDS) + list(SCALE_FIELDS) + sorted(options)
            close = difflib.get_close_matches(key, known, n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else f" (known: {', '.join(known)})"
            which = f" for estimator(s) {', '.join(estimators)}" if estimators else ""
            raise ConfigError(f"{where}: unknown parameter '{key}'{which}{hint}")
    return out


def load_params(path) -> dict:
    """Read and validate an overlay file (module docstring)."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{p}: no such parameter file")
    try:
        raw = yaml.safe_load(p.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as e:
        raise ConfigError(f"{p}: cannot parse parameter file: {str(e).splitlines()[0]}") from None
    return validate_params(raw or {}, str(p))


def effective_params(params: dict, estimator: str) -> dict:
    """The part of a validated overlay that ``estimator`` uses (noise values and the options it takes)."""
    opts = estimator_option_names([estimator])
    return {k: v for k, v in sorted(params.items()) if k in NOISE_FIELDS or k in SCALE_FIELDS or k in opts}


def estimator_options(params: dict, robot, estimator: str, where: str = "parameters") -> dict:
    """Keyword options for ``make_estimator(robot, estimator, options=...)`` from a validated overlay: its
    noise values as ``noise=NoiseParams`` (the robot config's values overridden), its options as they are.
    A value the estimator rejects is a one-line error naming ``where``."""
    eff = effective_params(params or {}, estimator)
    if not eff:
        return {}
    noise = {k: v for k, v in eff.items() if k in NOISE_FIELDS}
    out = {k: v for k, v in eff.items() if k not in NOISE_FIELDS and k not in SCALE_FIELDS}
    if noise or any(k in eff for k in SCALE_FIELDS):
        scale = {k: eff[k] for k in SCALE_FIELDS if k in eff}
        out["noise"] = NoiseParams.from_robot(robot, **scale, **noise)
    try:
        get_estimator(estimator)(robot, **out)
    except ConfigError as e:
        raise ConfigError(f"{where}: {e}") from None
    return out
