"""Scenarios: small declarative YAML files (``serow_lcd/configs/scenarios/*.yaml``) describing the floor's
friction patches and the gait commands; every random choice is drawn from the simulation seed.

A scenario file has two sections (see ``docs/simulation.md`` for every field)::

    name: my-floor
    floor:
      default_mu: 1.0                 # friction coefficient wherever no patch lies
      grid: {cell_m: 0.8, mu_values: [0.05, 0.2, 1.0], weights: [1, 1, 2], clear_radius_m: 0.6}
      patches: [{x: [2.0, 3.0], y: [-1.0, 1.0], mu: 0.1}]          # explicit rectangles (world frame, m)
      footstep_patches: {probability: 0.3, mu: [0.03, 0.1], size_m: [0.40, 0.30], start_after_s: 3.0}
    gait:
      step_duration_s: [0.85, 1.0]    # a value, or [min, max] drawn from the seed (0.6 to 1.0 s)
      double_support_ratio: 0.4       # share of each step with both feet down (0.1 to 0.5)
      commands: [{duration_s: 3, vx: 0.0}, {duration_s: 10, vx: 0.3, wz: 0.1}]   # or `random:` below
      random: {segment_s: [4, 9], modes: {forward: 4, turn: 2, sideways: 1, backward: 1, stop: 1}}

Later patches win over earlier ones: grid < explicit patches < footstep patches.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from ..errors import ConfigError
from .sensors import RealSensorEffects
from .walking import Command

SCENARIO_DIR = Path(__file__).resolve().parent.parent / "configs" / "scenarios"
MU_MIN, MU_MAX = 0.0, 5.0


@dataclass
class Patch:
    """A rectangle of floor with friction ``mu``: centre (x, y) m, half sizes (hx, hy) m, yaw rad."""

    cx: float
    cy: float
    hx: float
    hy: float
    mu: float
    yaw: float = 0.0
    source: str = "explicit"

    def contains(self, x: float, y: float) -> bool:
        dx, dy = x - self.cx, y - self.cy
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return abs(c * dx + s * dy) <= self.hx and abs(-s * dx + c * dy) <= self.hy

    def to_dict(self) -> dict:
        return {"center_m": [round(self.cx, 4), round(self.cy, 4)], "half_size_m": [round(self.hx, 4), round(self.hy, 4)],
                "yaw_rad": round(self.yaw, 4), "mu": round(self.mu, 4), "source": self.source}


@dataclass
class GridSpec:
    cell_m: float
    mu_values: list
    weights: list
    clear_radius_m: float = 1.0


@dataclass
class FootstepPatchSpec:
    probability: float
    mu: tuple
    size_m: tuple
    start_after_s: float = 3.0


@dataclass
class Scenario:
    name: str
    description: str
    default_mu: float
    grid: GridSpec | None
    patches: list
    footstep_patches: FootstepPatchSpec | None
    step_duration_s: tuple          # (min, max)
    double_support_ratio: float
    commands: list | None        # explicit [(duration_s, Command)]
    random: dict | None
    source: str = ""
    raw: dict = field(default_factory=dict)
    sensors: RealSensorEffects | None = None   # the ``sensors:`` section: real-sensor effects on top of the noise


def list_scenarios() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def load_scenario(name_or_path) -> Scenario:
    """A scenario by name (a file in ``serow_lcd/configs/scenarios``) or by path to a YAML file."""
    p = Path(str(name_or_path))
    if p.suffix not in (".yaml", ".yml"):
        p = SCENARIO_DIR / f"{name_or_path}.yaml"
    if not p.is_file():
        raise ConfigError(f"{name_or_path}: no such scenario (known: {', '.join(list_scenarios())}; or give a .yaml path)")
    try:
        raw = yaml.safe_load(p.read_text())
    except (OSError, yaml.YAMLError) as e:
        raise ConfigError(f"{p}: cannot parse scenario: {str(e).splitlines()[0]}") from None
    if not isinstance(raw, dict):
        raise ConfigError(f"{p}: a scenario must be a mapping")
    return parse_scenario(raw, str(p))


def _num(src, where, v, lo=-math.inf, hi=math.inf) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise ConfigError(f"{src}: {where} must be a number, got {v!r}") from None
    if not (lo <= x <= hi) or math.isnan(x):
        raise ConfigError(f"{src}: {where} = {x} is outside [{lo}, {hi}]")
    return x


def _range(src, where, v, lo, hi) -> tuple:
    if isinstance(v, (list, tuple)):
        if len(v) != 2:
            raise ConfigError(f"{src}: {where} must be a number or [min, max]")
        a, b = _num(src, where, v[0], lo, hi), _num(src, where, v[1], lo, hi)
        if b < a:
            raise ConfigError(f"{src}: {where} has min > max")
        return (a, b)
    x = _num(src, where, v, lo, hi)
    return (x, x)


def _map(src, where, v) -> dict:
    if v is None:
        return {}
    if not isinstance(v, dict):
        raise ConfigError(f"{src}: {where} must be a mapping, got {v!r}")
    return v


def _list(src, where, v) -> list:
    if v is None:
        return []
    if not isinstance(v, (list, tuple)):
        raise ConfigError(f"{src}: {where} must be a list, got {v!r}")
    return list(v)


_KNOWN_TOP = {"name", "description", "floor", "gait", "sensors"}
_KNOWN_FLOOR = {"default_mu", "grid", "patches", "footstep_patches"}
_KNOWN_GAIT = {"step_duration_s", "double_support_ratio", "commands", "random"}


def parse_scenario(raw: dict, src: str = "<scenario>") -> Scenario:
    for k in raw:
        if k not in _KNOWN_TOP:
            raise ConfigError(f"{src}: unknown field '{k}' (known: {', '.join(sorted(_KNOWN_TOP))})")
    floor = _map(src, "floor", raw.get("floor"))
    gait = _map(src, "gait", raw.get("gait"))
    for k in floor:
        if k not in _KNOWN_FLOOR:
            raise ConfigError(f"{src}: unknown field 'floor.{k}' (known: {', '.join(sorted(_KNOWN_FLOOR))})")
    for k in gait:
        if k not in _KNOWN_GAIT:
            raise ConfigError(f"{src}: unknown field 'gait.{k}' (known: {', '.join(sorted(_KNOWN_GAIT))})")
    default_mu = _num(src, "floor.default_mu", floor.get("default_mu", 1.0), 0.001, MU_MAX)
    grid = None
    if floor.get("grid") is not None:
        g = _map(src, "floor.grid", floor["grid"])
        vals = [_num(src, "floor.grid.mu_values", v, 0.001, MU_MAX) for v in _list(src, "floor.grid.mu_values", g.get("mu_values"))]
        if not vals:
            raise ConfigError(f"{src}: floor.grid.mu_values must list at least one friction coefficient")
        w = [_num(src, "floor.grid.weights", v, 0.0) for v in _list(src, "floor.grid.weights", g.get("weights", [1.0] * len(vals)))]
        if len(w) != len(vals) or sum(w) <= 0:
            raise ConfigError(f"{src}: floor.grid.weights must have one positive weight per mu value")
        grid = GridSpec(cell_m=_num(src, "floor.grid.cell_m", g.get("cell_m", 0.8), 0.1, 100.0), mu_values=vals,
                        weights=w, clear_radius_m=_num(src, "floor.grid.clear_radius_m", g.get("clear_radius_m", 1.0), 0.0))
    patches = []
    for i, pt in enumerate(_list(src, "floor.patches", floor.get("patches"))):
        pt = _map(src, f"floor.patches[{i}]", pt)
        x = _range(src, f"floor.patches[{i}].x", pt.get("x"), -1e4, 1e4)
        y = _range(src, f"floor.patches[{i}].y", pt.get("y"), -1e4, 1e4)
        patches.append(Patch(cx=0.5 * (x[0] + x[1]), cy=0.5 * (y[0] + y[1]), hx=0.5 * (x[1] - x[0]), hy=0.5 * (y[1] - y[0]),
                             mu=_num(src, f"floor.patches[{i}].mu", pt.get("mu"), 0.001, MU_MAX)))
    fp = None
    if floor.get("footstep_patches") is not None:
        f = _map(src, "floor.footstep_patches", floor["footstep_patches"])
        size = f.get("size_m", [0.4, 0.3])
        if not isinstance(size, (list, tuple)) or len(size) != 2:
            raise ConfigError(f"{src}: floor.footstep_patches.size_m must be [length, width]")
        fp = FootstepPatchSpec(probability=_num(src, "floor.footstep_patches.probability", f.get("probability", 0.3), 0.0, 1.0),
                               mu=_range(src, "floor.footstep_patches.mu", f.get("mu", [0.05, 0.1]), 0.001, MU_MAX),
                               size_m=(_num(src, "size_m", size[0], 0.05, 10), _num(src, "size_m", size[1], 0.05, 10)),
                               start_after_s=_num(src, "floor.footstep_patches.start_after_s", f.get("start_after_s", 3.0), 0.0))
    step = _range(src, "gait.step_duration_s", gait.get("step_duration_s", [0.85, 1.0]), 0.6, 1.0)
    dsr = _num(src, "gait.double_support_ratio", gait.get("double_support_ratio", 0.4), 0.1, 0.5)
    commands = None
    if gait.get("commands") is not None:
        commands = []
        for i, c in enumerate(_list(src, "gait.commands", gait["commands"])):
            if not isinstance(c, dict):
                raise ConfigError(f"{src}: gait.commands[{i}] must be a mapping")
            commands.append((_num(src, f"gait.commands[{i}].duration_s", c.get("duration_s"), 0.0, 1e6),
                             Command(vx=_num(src, f"gait.commands[{i}].vx", c.get("vx", 0.0), -0.4, 0.4),
                                     vy=_num(src, f"gait.commands[{i}].vy", c.get("vy", 0.0), -0.2, 0.2),
                                     wz=_num(src, f"gait.commands[{i}].wz", c.get("wz", 0.0), -0.5, 0.5))))
        if not commands:
            raise ConfigError(f"{src}: gait.commands is empty")
    rnd = gait.get("random")
    if commands is None and rnd is None:
        rnd = {}
    if rnd is not None and not isinstance(rnd, dict):
        raise ConfigError(f"{src}: gait.random must be a mapping")
    return Scenario(name=str(raw.get("name", Path(src).stem)), description=str(raw.get("description", "")),
                    default_mu=default_mu, grid=grid, patches=patches, footstep_patches=fp, step_duration_s=step,
                    double_support_ratio=dsr, commands=commands, random=rnd, source=src, raw=raw,
                    sensors=_sensors(src, raw.get("sensors")))


def _sensors(src: str, sec) -> RealSensorEffects | None:
    """The optional ``sensors:`` section (:class:`serow_lcd.sim.sensors.RealSensorEffects`; every key optional)."""
    if sec is None:
        return None
    if not isinstance(sec, dict):
        raise ConfigError(f"{src}: sensors must be a mapping")
    known = RealSensorEffects.__dataclass_fields__
    unknown = sorted(set(sec) - set(known))
    if unknown:
        raise ConfigError(f"{src}: sensors: unknown key(s) {', '.join(unknown)} (known: {', '.join(known)})")
    return RealSensorEffects(**{k: _num(src, f"sensors.{k}", v, 0.0, 1e4) for k, v in sec.items()})


# ----- random gait commands
_MODES = {
    # mode: (vx range, vy range, |wz| range) in m/s, m/s, rad/s
    "forward": ((0.18, 0.32), (0.0, 0.0), (0.0, 0.08)),
    "turn": ((0.08, 0.22), (0.0, 0.0), (0.12, 0.28)),
    "sideways": ((0.0, 0.06), (0.04, 0.09), (0.0, 0.0)),
    "backward": ((-0.14, -0.06), (0.0, 0.0), (0.0, 0.0)),
    "turn_in_place": ((0.0, 0.0), (0.0, 0.0), (0.15, 0.28)),
    "stop": ((0.0, 0.0), (0.0, 0.0), (0.0, 0.0)),
}
DEFAULT_MODE_WEIGHTS = {"forward": 5, "turn": 2, "sideways": 1, "backward": 1, "turn_in_place": 0.0, "stop": 0.7}


def command_schedule(sc: Scenario, duration_s: float, rng: np.random.Generator) -> list:
    """[(t_start_s, Command)] covering ``duration_s``: the scenario's explicit list (repeated), or random
    segments drawn from ``rng``. The first 2 s always stand/step in place."""
    out = [(0.0, Command())]
    t = 2.0
    if sc.commands is not None:
        while t < duration_s:
            for d, c in sc.commands:
                out.append((t, c))
                t += d
                if t >= duration_s:
                    break
            if sum(d for d, _ in sc.commands) <= 0:
                break
        return out
    r = sc.random or {}
    seg = _range(sc.source, "gait.random.segment_s", r.get("segment_s", [4.0, 9.0]), 0.5, 1e4)
    weights = dict(DEFAULT_MODE_WEIGHTS)
    for k, v in _map(sc.source, "gait.random.modes", r.get("modes")).items():
        if k not in _MODES:
            raise ConfigError(f"{sc.source}: gait.random.modes: unknown mode '{k}' (known: {', '.join(_MODES)})")
        weights[k] = _num(sc.source, f"gait.random.modes.{k}", v, 0.0)
    names = [k for k in _MODES if weights.get(k, 0) > 0]
    if not names:
        raise ConfigError(f"{sc.source}: gait.random.modes gives every mode zero weight")
    w = np.array([weights[k] for k in names], dtype=float)
    w /= w.sum()
    while t < duration_s:
        mode = names[int(rng.choice(len(names), p=w))]
        (vx0, vx1), (vy0, vy1), (wz0, wz1) = _MODES[mode]
        sgn_y = 1.0 if rng.random() < 0.5 else -1.0
        sgn_w = 1.0 if rng.random() < 0.5 else -1.0
        cmd = Command(vx=float(rng.uniform(vx0, vx1)), vy=sgn_y * float(rng.uniform(vy0, vy1)),
                      wz=sgn_w * float(rng.uniform(wz0, wz1)))
        out.append((t, cmd))
        t += float(rng.uniform(*seg))
    return out


class FrictionMap:
    """mu(x, y) of the floor: default, then the seeded grid, explicit patches and footstep patches (last wins)."""

    def __init__(self, sc: Scenario, rng: np.random.Generator):
        self.sc = sc
        self.default_mu = sc.default_mu
        self.grid = sc.grid
        self._grid_seed = int(rng.integers(0, 2**31 - 1))
        self._cells: dict = {}
        self.patches: list = list(sc.patches)
        if self.grid is not None:
            w = np.asarray(self.grid.weights, dtype=float)
            self._cum = np.cumsum(w / w.sum())

    def cell_mu(self, i: int, j: int) -> float:
        key = (i, j)
        mu = self._cells.get(key)
        if mu is None:
            g = self.grid
            cx, cy = (i + 0.5) * g.cell_m, (j + 0.5) * g.cell_m
            if math.hypot(cx, cy) < g.clear_radius_m:
                mu = self.default_mu
            else:
                u = np.random.default_rng([self._grid_seed, i & 0xFFFFFFFF, j & 0xFFFFFFFF]).random()
                mu = float(self.grid.mu_values[int(np.searchsorted(self._cum, u, side="right"))])
            self._cells[key] = mu
        return mu

    def mu_at(self, x: float, y: float) -> float:
        for p in reversed(self.patches):
            if p.contains(x, y):
                return p.mu
        if self.grid is not None:
            c = self.grid.cell_m
            return self.cell_mu(math.floor(x / c), math.floor(y / c))
        return self.default_mu

    def add_patch(self, p: Patch) -> None:
        self.patches.append(p)

    def describe(self) -> dict:
        """JSON-ready description for the log's metadata: default, grid spec, visited grid cells, patches."""
        d = {"default_mu": self.default_mu, "patches": [p.to_dict() for p in self.patches]}
        if self.grid is not None:
            d["grid"] = {"cell_m": self.grid.cell_m, "mu_values": self.grid.mu_values, "weights": self.grid.weights,
                         "cells_visited": [[i, j, mu] for (i, j), mu in sorted(self._cells.items())]}
        return d
