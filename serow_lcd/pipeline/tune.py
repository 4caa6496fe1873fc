"""``serow-lcd tune``: fit an estimator's noise values to a robot's logs, against their mocap, with Optuna.

Objective (minimised), over the fit logs L::

    J = mean_{log in L} [ pos_rmse_m(log) + rot_weight * rot_rmse_deg(log) ]

with ``pos_rmse_m`` the 3-D base position RMSE (m; the ``pos RMSE`` of ``compare``: no alignment beyond the
shared initial pose), ``rot_rmse_deg`` the root sum of squares of the roll, pitch and yaw RMSEs (deg), and
``rot_weight`` 0.01 m/deg by default (one degree of orientation error costs as much as a centimetre). A trial
whose estimate fails or is not finite on any log fails (the sampler learns nothing from it).

Searched (log-uniform): the :class:`serow_lcd.estimation.models.NoiseParams` values that the robot config
does not measure, ``imu_noise_inflation``, and the weighting's floor ``p_min`` (:data:`SEARCH`), each within
a factor around its baseline (the robot config's value, or ``--params``). The first trial is the baseline, so
the tuned value of J on the fit logs is never worse than the baseline's. The sampler is TPE, seeded; the
study lives in ``DIR/tune.db`` (SQLite), so an interrupted ``tune`` resumes with the trials it had, and a
second call with more ``--trials`` goes on from there. Contact probabilities do not depend on these values:
each log is read and classified once, then every trial only re-runs the estimator.

Held-out logs (``--test``) are never used for fitting: they are read after the search, and the report gives
baseline and tuned figures on both sets. Outputs: ``tuned.yaml`` (an overlay for ``run``/``compare
--params``), ``tune.json`` (this result), ``tune.md`` (the tables), ``tune.db`` (the study).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from ..errors import ConfigError, SerowError
from ..results import Result, atomic_write_text

DEFAULT_ROT_WEIGHT = 0.01  # m per deg
# name -> (low, high) factor on the baseline value, searched log-uniformly; p_min and the inflation absolute
SEARCH = {
    "imu_noise_inflation": (1.0, 10.0),
    "gyro_bias_rw_rad_s2_sqrt_hz": (0.1, 10.0),
    "accel_bias_rw_m_s3_sqrt_hz": (0.1, 10.0),
    "encoder_noise_rad": (0.1, 10.0),
    "kin_floor_position_m": (0.1, 10.0),
    "kin_floor_orientation_rad": (0.1, 10.0),
    "contact_position_rw_m_sqrt_s": (0.1, 10.0),
    "contact_orientation_rw_rad_sqrt_s": (0.1, 10.0),
    "p_min": (1e-4, 0.1),
}
ABSOLUTE = ("imu_noise_inflation", "p_min")


@dataclass
class TuneResult(Result):
    out: str
    estimator: str
    contact: str
    weighting: str
    robot: str
    fit_logs: list
    test_logs: list
    objective: str
    trials: int
    trials_failed: int
    baseline: dict
    tuned: dict
    figures: list = field(default_factory=list)    # per split x {baseline, tuned}: J, mean pos / rot RMSE
    per_log: list = field(default_factory=list)
    files: dict = field(default_factory=dict)

    def summary(self) -> str:
        head = (f"tune {self.estimator} / {self.contact} on {len(self.fit_logs)} fit log(s), "
                f"{len(self.test_logs)} held-out: {self.trials} trials ({self.trials_failed} failed)")
        return "\n".join([head,
                          "", tables_markdown(self), "",
                          "wrote " + ", ".join(sorted(Path(v).name for v in self.files.values())) + f" in {self.out}"])


def _sig(x: float, digits: int = 4) -> float:
    return float(f"{x:.{digits}g}")


def log_score(metrics: dict, rot_weight: float) -> dict:
    """``pos_rmse_m``, ``rot_rmse_deg`` and the objective term of one run's metrics (module docstring)."""
    pos = math.sqrt(sum(v * v for v in metrics["position_rmse_m"].values()))
    rot = math.sqrt(sum(v * v for v in metrics["orientation_rmse_deg"].values()))
    return {"pos_rmse_m": pos, "rot_rmse_deg": rot, "objective": pos + rot_weight * rot}


class _Problem:
    """The logs read and classified once; :meth:`evaluate` runs the estimator with a parameter set."""

    def __init__(self, logs, robot, estimator, contact, weighting, model, rot_weight):
        from .run import contact_probabilities, load_log, reference

        self.robot, self.estimator, self.weighting, self.rot_weight = robot, estimator, weighting, rot_weight
        self.items = []
        for p in logs:
            log, name = load_log(p, robot)
            if reference(log)[0] is None:
                raise ConfigError(f"{p}: no mocap or ground truth: cannot tune against it")
            self.items.append((name, log, contact_probabilities(log, robot, contact, model=model)))

    def evaluate(self, params: dict) -> list:
        from .params import estimator_options
        from .run import estimate, score

        opts = estimator_options(params, self.robot, self.estimator)
        out = []
        for name, log, probs in self.items:
            m = score(estimate(log, self.robot, probs, self.estimator, self.weighting, opts), log)
            s = log_score(m, self.rot_weight)
            if not all(math.isfinite(v) for v in s.values()):
                raise ConfigError(f"{name}: non-finite error figures")
            out.append(dict(s, log=name))
        return out


def _study_name(fit_digests, estimator, contact, weighting, model, robot_digest, rot_weight, baseline, seed) -> str:
    blob = json.dumps({"logs": fit_digests, "estimator": estimator, "contact": contact, "weighting": weighting,
                       "model": model, "robot": robot_digest, "rot_weight": rot_weight, "baseline": baseline,
                       "search": SEARCH, "seed": seed}, sort_keys=True, default=str)
    return "tune-" + hashlib.sha256(blob.encode()).hexdigest()[:16]


def baseline_params(robot, params=None) -> dict:
    """The values the search starts from: the robot config's noise (``NoiseParams.from_robot``) and the
    default inflation, overridden by the overlay ``params``."""
    import inspect

    from ..estimation.models import NoiseParams
    from .params import SCALE_FIELDS

    n = dataclasses.asdict(NoiseParams.from_robot(robot))
    base = {k: n[k] for k in SEARCH if k in n}
    base["imu_noise_inflation"] = float(inspect.signature(NoiseParams.from_robot).parameters["imu_noise_inflation"].default)
    for k, v in (params or {}).items():
        if k in SEARCH or k in SCALE_FIELDS:
            base[k] = float(v)
    return base


def tune(logs, estimator: str = "ekf", contact: str = "lcd", trials: int = 30, out="tune", test=(), seed: int = 0,
         weighting: str = "prob", model=None, robot="talos", rot_weight: float = DEFAULT_ROT_WEIGHT, params=None,
         progress: bool = True) -> TuneResult:
    """Fit the noise values of ``estimator`` to ``logs`` (module docstring); ``test``: held-out logs."""
    try:
        import optuna
    except ModuleNotFoundError:
        raise ConfigError("tune needs Optuna: pip install optuna") from None
    from ..contact import CONTACT_SOURCES
    from ..estimation.base import get_estimator
    from .common import load_robot
    from .engine import Digests
    from .params import load_params, validate_params

    fit, test = [str(p) for p in logs], [str(p) for p in test or ()]
    if not fit:
        raise ConfigError("tune: give at least one log to fit on")
    both = sorted(set(fit) & set(test))
    if both:
        raise ConfigError(f"tune: {both[0]} is both a fit log and a --test log; held-out logs must stay out of the fit")
    if not (isinstance(trials, int) and trials >= 1):
        raise ConfigError(f"tune: --trials must be a positive integer, got {trials!r}")
    if not (math.isfinite(rot_weight) and rot_weight >= 0):
        raise ConfigError(f"tune: --rot-weight must be >= 0, got {rot_weight}")
    get_estimator(estimator)
    if contact not in CONTACT_SOURCES:
        raise ConfigError(f"unknown contact source '{contact}' (known: {', '.join(CONTACT_SOURCES)})")
    for p in fit + test:
        if not Path(p).exists():
            raise ConfigError(f"{p}: no such log")
    rob = load_robot(robot)
    extra = {} if params is None else (validate_params(params, "params", [estimator]) if isinstance(params, dict)
                                       else load_params(params))
    base = baseline_params(rob, extra)
    fixed = {k: v for k, v in extra.items() if k not in SEARCH}  # options of the overlay, kept as they are
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    dig = Digests(out)
    name = _study_name([dig.file(p) for p in fit], estimator, contact, weighting, model, dig.robot(rob.config),
                       rot_weight, {**base, **fixed}, seed)
    dig.save()

    problem = _Problem(fit, rob, estimator, contact, weighting, model, rot_weight)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = f"sqlite:///{(out / 'tune.db').resolve()}"
    study = optuna.create_study(study_name=name, storage=storage, direction="minimize", load_if_exists=True,
                                sampler=optuna.samplers.TPESampler(seed=seed))
    finished = [t for t in study.trials if t.state in (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.FAIL)]
    if not study.trials:
        study.enqueue_trial({k: base[k] for k in SEARCH})

    def objective(trial):
        values = {}
        for k, (lo, hi) in SEARCH.items():
            lo_v, hi_v = (lo, hi) if k in ABSOLUTE else (base[k] * lo, base[k] * hi)
            lo_v, hi_v = min(lo_v, base[k]), max(hi_v, base[k])
            values[k] = trial.suggest_float(k, lo_v, hi_v, log=True)
        scores = problem.evaluate({**fixed, **values})
        trial.set_user_attr("per_log", scores)
        return float(np.mean([s["objective"] for s in scores]))

    todo = trials - len(finished)
    if todo > 0:
        from tqdm import tqdm

        bar = tqdm(total=trials, initial=len(finished), desc="tune", unit="trial", disable=not progress)

        def tick(study, trial):
            bar.update()
            try:
                bar.set_postfix_str(f"best J {study.best_value:.5f}")
            except ValueError:
                pass

        try:
            study.optimize(objective, n_trials=todo, callbacks=[tick],
                           catch=(SerowError, ArithmeticError, np.linalg.LinAlgError, RuntimeError, ValueError))
        finally:
            bar.close()
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    if not done:
        raise ConfigError(f"tune: every trial failed on {', '.join(fit)}")
    best = {k: _sig(v) for k, v in study.best_trial.params.items()}
    tuned = {**fixed, **best}
    baseline = {**fixed, **{k: base[k] for k in SEARCH}}

    figures, per_log = [], []
    sets = [("fit", problem)]
    if test:
        sets.append(("test", _Problem(test, rob, estimator, contact, weighting, model, rot_weight)))
    for split, prob in sets:
        for which, values in (("baseline", baseline), ("tuned", tuned)):
            scores = prob.evaluate(values)
            per_log += [dict(s, split=split, params=which) for s in scores]
            figures.append({"split": split, "params": which, "n_logs": len(scores),
                            "objective": float(np.mean([s["objective"] for s in scores])),
                            "pos_rmse_m": float(np.mean([s["pos_rmse_m"] for s in scores])),
                            "rot_rmse_deg": float(np.mean([s["rot_rmse_deg"] for s in scores]))})
    res = TuneResult(out=str(out), estimator=estimator, contact=contact, weighting=weighting, robot=rob.config.name,
                     fit_logs=fit, test_logs=test,
                     objective=f"mean over logs of pos_rmse_m + {rot_weight:g} m/deg * rot_rmse_deg",
                     trials=len(study.trials), trials_failed=sum(t.state == optuna.trial.TrialState.FAIL
                                                                  for t in study.trials),
                     baseline=baseline, tuned=tuned, figures=figures, per_log=per_log)
    files = {"params": str(out / "tuned.yaml"), "json": str(out / "tune.json"), "markdown": str(out / "tune.md"),
             "study": str(out / "tune.db")}
    res.files = files
    overlay = dict(tuned, meta={"estimator": estimator, "contact": contact, "weighting": weighting,
                                "robot": rob.config.name, "objective": res.objective, "fit_logs": fit,
                                "test_logs": test, "trials": res.trials, "seed": seed, "study": name})
    atomic_write_text(files["params"], "# serow-lcd parameter overlay written by serow-lcd tune "
                      "(run/compare --params FILE)\n" + yaml.safe_dump(overlay, sort_keys=False))
    atomic_write_text(files["markdown"], f"# tune {estimator} / {contact}\n\n" + tables_markdown(res) + "\n")
    atomic_write_text(files["json"], res.to_json() + "\n")
    return res


def tables_markdown(res: TuneResult) -> str:
    lines = [f"Objective: {res.objective}", "",
             "| logs | parameters | n | objective | pos RMSE [m] | rot RMSE [deg] |", "|---|---|---:|---:|---:|---:|"]
    for f in res.figures:
        lines.append(f"| {f['split']} | {f['params']} | {f['n_logs']} | {f['objective']:.5f} | {f['pos_rmse_m']:.4f} "
                     f"| {f['rot_rmse_deg']:.3f} |")
    lines += ["", "| parameter | baseline | tuned |", "|---|---:|---:|"]
    for k in res.tuned:
        lines.append(f"| {k} | {res.baseline.get(k, '-'):.4g} | {res.tuned[k]:.4g} |"
                     if isinstance(res.tuned[k], float) else f"| {k} | {res.baseline.get(k, '-')} | {res.tuned[k]} |")
    return "\n".join(lines)
