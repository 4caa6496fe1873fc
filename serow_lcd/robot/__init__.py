"""Robot model: Pinocchio kinematics plus a per-robot config.

Knows nothing about logs. For joint positions ``q_j`` (the actuated joints, in the model's order,
``Robot.joint_names``) it gives each foot's pose in the base frame with its Jacobian with respect to
``q_j``, and the base-to-IMU transform (TALOS's IMU moves with the torso joints).
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np
import pinocchio as pin
import yaml

from ..errors import ConfigError
from ..geometry.frames import GRAVITY_M_S2
from ..geometry.so3 import skew
from ..jit import resolve_backend
from .frames import add_frames, config_frame

CONFIG_DIR = Path(__file__).parents[1] / "configs" / "robots"


def model_dir() -> Path:
    """Directory of example-robot-data's robot descriptions (installed with the package, never downloaded)."""
    import example_robot_data as erd

    return Path(erd.getModelPath("talos_data/robots/talos_reduced.urdf"))


@dataclass
class FootConfig:
    name: str
    sole_frame: str
    ft_frame: str
    imu_frame: Optional[str] = None
    contact: str = "flat"  # "flat" (6-D contact) or "point" (3-D contact)
    length_m: float = 0.2
    width_m: float = 0.1


@dataclass
class RobotConfig:
    """A per-robot configuration (YAML or JSON file; see ``serow_lcd/configs/robots/talos.yaml``)."""

    name: str
    urdf: str
    srdf: Optional[str]
    base_frame: str
    imu_frame: str
    R_frame_imu: np.ndarray
    feet: dict
    topics: dict
    joint_map: dict = field(default_factory=dict)
    noise: dict = field(default_factory=dict)
    contact: dict = field(default_factory=dict)
    reference_posture: Optional[str] = None
    source: str = ""
    # base-IMU measurement ranges (readings at +-range are saturated); defaults: +-16 g and +-2000 deg/s
    accel_range_m_s2: float = 16.0 * GRAVITY_M_S2
    gyro_range_rad_s: float = float(np.radians(2000.0))
    frames: dict = field(default_factory=dict)  # extra frames {name: frames.FrameSpec} (config ``frames:``)

    @classmethod
    def load(cls, name_or_path: str | os.PathLike) -> "RobotConfig":
        """Load a config by robot name (``talos``, ``icub``...) or by file path."""
        p = Path(name_or_path)
        if not p.suffix:
            p = CONFIG_DIR / f"{name_or_path}.yaml"
        if not p.is_file():
            known = ", ".join(sorted(x.stem for x in CONFIG_DIR.glob("*.yaml")))
            raise ConfigError(f"{name_or_path}: no such robot config (known robots: {known})")
        try:
            text = p.read_text()
            raw = json.loads(text) if p.suffix == ".json" else yaml.safe_load(text)
        except (OSError, ValueError, yaml.YAMLError) as e:
            raise ConfigError(f"{p}: cannot parse robot config: {str(e).splitlines()[0]}") from None
        from .schema import validate_config_dict
        validate_config_dict(raw, p)  # one-line errors naming the file and the field (feet, topics, noise...)
        if not isinstance(raw, dict):
            raise ConfigError(f"{p}: robot config must be a mapping")
        for key in ("name", "urdf", "base_frame", "imu", "feet", "topics"):
            if key not in raw:
                raise ConfigError(f"{p}: robot config lacks the field '{key}'")
        feet = {}
        for fname, f in raw["feet"].items():
            for key in ("sole_frame", "ft_frame"):
                if key not in f:
                    raise ConfigError(f"{p}: foot '{fname}' lacks the field '{key}'")
            feet[fname] = FootConfig(name=fname, **f)
        imu_frame, frames = _imu_and_frames(raw, p)
        R = np.asarray(raw["imu"].get("R_frame_imu", np.eye(3)), dtype=float)
        if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
            raise ConfigError(f"{p}: imu.R_frame_imu is not a 3x3 rotation matrix")
        ranges = {k: float(raw["imu"][k]) for k in ("accel_range_m_s2", "gyro_range_rad_s")
                  if raw["imu"].get(k) is not None}  # validated by robot.schema
        return cls(name=raw["name"], urdf=raw["urdf"], srdf=raw.get("srdf"), base_frame=raw["base_frame"],
                   imu_frame=imu_frame, R_frame_imu=R, feet=feet, topics=raw["topics"],
                   joint_map=raw.get("joint_map") or {}, noise=raw.get("noise") or {},
                   contact=raw.get("contact") or {}, reference_posture=raw.get("reference_posture"),
                   source=str(p), frames=frames, **ranges)

    def frame_names(self) -> list:
        """Every frame the config names: base, IMU, and each foot's sole, F/T and foot-IMU frames."""
        out = [self.base_frame, self.imu_frame]
        for f in self.feet.values():
            out += [f.sole_frame, f.ft_frame] + ([f.imu_frame] if f.imu_frame else [])
        return out

    def resolve(self, rel: str) -> Path:
        """A model file path: absolute, relative to the config file, or inside example-robot-data."""
        p = Path(rel)
        if p.is_absolute():
            return p
        near = Path(self.source).parent / p
        if self.source and near.is_file():
            return near
        return model_dir() / p


def _imu_and_frames(raw: dict, p: Path) -> tuple[str, dict]:
    """The IMU frame name and the config-defined frames ({name: FrameSpec}) of a raw config.

    ``imu:`` takes ``frame: NAME`` (a link, joint or URDF ``<sensor>``), ``sensor: NAME`` (the same, said
    explicitly), or ``parent: NAME`` with ``xyz`` (m) / ``rpy`` (rad) and an optional ``name`` (default
    ``imu``): a frame fixed on that parent. ``frames:`` defines more fixed frames the same way."""
    imu = raw["imu"]
    if not isinstance(imu, dict):
        raise ConfigError(f"{p}: 'imu' must be a mapping (frame, sensor, or parent with xyz/rpy)")
    frames_raw = raw.get("frames") or {}
    if not isinstance(frames_raw, dict):
        raise ConfigError(f"{p}: 'frames' must be a mapping of frame name to {{parent, xyz, rpy}}")
    frames = {str(k): config_frame(str(k), v, str(p)) for k, v in frames_raw.items()}
    given = [k for k in ("frame", "sensor", "parent") if imu.get(k)]
    if len(given) != 1:
        raise ConfigError(f"{p}: 'imu' needs exactly one of 'frame', 'sensor' or 'parent' (with xyz/rpy), "
                          f"got {', '.join(given) or 'none'}")
    if given[0] != "parent":
        return str(imu[given[0]]), frames
    name = str(imu.get("name", "imu"))
    frames[name] = config_frame(name, {k: imu[k] for k in ("parent", "xyz", "rpy") if k in imu}, f"{p}: imu")
    return name, frames


@dataclass
class JointMatch:
    """A log's joints against the model's (:meth:`Robot.match_joints`): ``log_cols`` (K,) the log columns
    the model has, ``model_idx`` (K,) their index in ``Robot.joint_names``, ``ignored`` the log joints the
    model lacks, ``held`` the model joints the log lacks (held at the reference posture)."""

    log_cols: np.ndarray
    model_idx: np.ndarray
    ignored: list
    held: list


@dataclass
class FootKinematics:
    """One foot's kinematics for given joint positions, in the base frame.

    ``R_bf`` (3,3), ``p_bf`` (3,) m: sole pose in the base frame; ``J_bf`` (6, nj): d[p_bf; theta_bf]/dq_j
    with the linear rows first and the angular rows in the base frame (a small joint change dq moves the
    sole by ``J[:3] @ dq`` and rotates it by ``exp(J[3:] @ dq) @ R_bf``)."""

    R_bf: np.ndarray
    p_bf: np.ndarray
    J_bf: np.ndarray


class Robot:
    """Pinocchio model of a floating-base robot from a :class:`RobotConfig`."""

    def __init__(self, config: RobotConfig | str = "talos"):
        self.config = config if isinstance(config, RobotConfig) else RobotConfig.load(config)
        cfg = self.config
        urdf = cfg.resolve(cfg.urdf)
        from .schema import build_urdf_model, load_reference_postures
        self.model = build_urdf_model(urdf, cfg.source)  # ConfigError if missing or not a URDF
        self.added_frames = add_frames(self.model, cfg.frame_names(), cfg.frames, urdf)
        self.data = self.model.createData()
        for frame in cfg.frame_names():
            if not self.model.existFrame(frame):
                raise ConfigError(f"{cfg.source}: frame '{frame}' is not in {urdf.name} (as a link, joint or "
                                  f"<sensor>) nor in the config's 'frames:'")
        self.joint_names = [n for n in self.model.names[2:]]  # skip 'universe' and the free flyer
        for j in self.model.joints[2:]:
            if j.nq != 1 or j.nv != 1:
                raise ConfigError(f"{cfg.source}: joint {j.shortname()} is not 1-dof; only 1-dof joints are supported")
        self.nj = len(self.joint_names)
        self.mass_kg = float(pin.computeTotalMass(self.model))
        self.weight_n = self.mass_kg * GRAVITY_M_S2
        self._q_ref = pin.neutral(self.model)
        if cfg.srdf and cfg.reference_posture:
            srdf = cfg.resolve(cfg.srdf)
            load_reference_postures(self.model, srdf, cfg.source)
            if cfg.reference_posture in self.model.referenceConfigurations:
                self._q_ref = self.model.referenceConfigurations[cfg.reference_posture].copy()

    # ----- joint bookkeeping
    @property
    def feet(self) -> list[str]:
        return list(self.config.feet.keys())

    def reference_joints(self) -> np.ndarray:
        """Joint positions of the reference posture (``half_sitting`` for TALOS), (nj,) rad."""
        return self._q_ref[7:].copy()

    def joint_index(self, log_names) -> np.ndarray:
        """For joint names as a log writes them, their index in ``joint_names`` (after the joint map).
        Raises ConfigError naming the first joint the robot does not have."""
        names = [self.config.joint_map.get(n, n) for n in log_names]
        lookup = {n: i for i, n in enumerate(self.joint_names)}
        out = []
        for raw, n in zip(log_names, names):
            if n not in lookup:
                raise ConfigError(f"joint '{raw}' is not a joint of robot '{self.config.name}'")
            out.append(lookup[n])
        return np.asarray(out, dtype=int)

    def required_joints(self) -> list[str]:
        """Joints on the chains from the base frame to every sole and to the IMU frame: the estimator needs
        them from the log (the others, when the log lacks them, are held at the reference posture)."""
        def chain(frame):
            jid = self.model.frames[self.model.getFrameId(frame)].parentJoint
            return {j for j in self.model.supports[jid] if j >= 2}

        base = chain(self.config.base_frame)
        need = set()
        for fr in [self.config.imu_frame] + [f.sole_frame for f in self.config.feet.values()]:
            need |= chain(fr) ^ base  # the joints between the base and that frame
        names = {self.model.names[j] for j in need}
        return [n for n in self.joint_names if n in names]

    def match_joints(self, log_names) -> JointMatch:
        """How a log's joints (names as the log writes them) map onto the model's (after the joint map): the
        log columns the model has, their model indices, the log joints the model lacks (ignored) and the
        model joints the log lacks (held at the reference posture). Never raises; see :meth:`check_joints`."""
        names = [self.config.joint_map.get(n, n) for n in log_names]
        lookup = {n: i for i, n in enumerate(self.joint_names)}
        cols = [c for c, n in enumerate(names) if n in lookup]
        idx = [lookup[names[c]] for c in cols]
        have = set(idx)
        return JointMatch(log_cols=np.asarray(cols, dtype=int), model_idx=np.asarray(idx, dtype=int),
                          ignored=[log_names[c] for c, n in enumerate(names) if n not in lookup],
                          held=[n for i, n in enumerate(self.joint_names) if i not in have])

    def check_joints(self, log_names, where: str = "joints") -> JointMatch:
        """:meth:`match_joints`, raising ConfigError when the log lacks joints the estimator needs
        (:meth:`required_joints`) or shares no joint with the model."""
        m = self.match_joints(log_names)
        missing = [n for n in self.required_joints() if n in set(m.held)]
        if missing:
            extra = (f" (the log's joints the model lacks: {', '.join(m.ignored[:6])}{'...' if len(m.ignored) > 6 else ''};"
                     " if one of them is a missing joint under another name, map it in the config's joint_map)"
                     if m.ignored else "")
            raise ConfigError(f"{where}: joints the leg kinematics need are missing: {', '.join(missing)}{extra}")
        if len(m.model_idx) == 0 and self.nj:
            raise ConfigError(f"{where}: no joint of the log is a joint of robot '{self.config.name}' "
                              f"(log joints: {', '.join(list(log_names)[:5])}...)")
        return m

    def full_q(self, q_j: np.ndarray, p_wb=(0.0, 0.0, 0.0), quat_wb=(0.0, 0.0, 0.0, 1.0)) -> np.ndarray:
        """Pinocchio configuration (nq,) from the base pose and joint positions (nj,)."""
        q = np.empty(self.model.nq)
        q[:3] = p_wb
        q[3:7] = quat_wb
        q[7:] = q_j
        return q

    # ----- kinematics in the base frame
    # The hot path runs on a second, smaller Pinocchio model built once on first use: the URDF with a fixed
    # base (its root link is the model's world) reduced to the joints on the chains from the root to the base,
    # IMU and sole frames (legs and torso for TALOS; arms, head and grippers cannot move these frames).
    # Poses relative to the base and their joint Jacobians are the same as in the full floating-base model,
    # at about a tenth of the cost.
    def kinematic_model(self) -> "_KinModel":
        """The reduced fixed-base model the kinematics run on (built once, on first use): ``cols`` (nr,)
        the reduced joints' indices into :attr:`joint_names`, ``sole_ids`` {foot: frame id}, ``R_frame_imu``
        the config's mounting rotation, ``base_fixed`` (the base frame is the model's root: poses and
        Jacobians are then in the base frame) and ``sensor_frames(q_j)``, Pinocchio's poses and Jacobians of
        the IMU frame and the soles (the compiled leg kinematics' input)."""
        km = getattr(self, "_kin_model", None)
        if km is None:
            km = self._kin_model = _KinModel(self)
        return km

    def kinematic_joint_indices(self) -> np.ndarray:
        """Indices (into :attr:`joint_names`) of the joints that move the base, IMU and sole frames relative
        to each other: the joints the kinematics read."""
        return self.kinematic_model().cols.copy()

    def foot_kinematics(self, q_j: np.ndarray, jacobians: bool = True) -> dict:
        """Every foot's sole pose in the base frame (and its Jacobian wrt ``q_j``): ``{foot: FootKinematics}``."""
        feet, _ = self.kinematic_model().compute(np.asarray(q_j, dtype=float), jacobians, imu=False)
        return feet

    def sensor_kinematics(self, q_j: np.ndarray, jacobians: bool = True) -> tuple[dict, "FootKinematics"]:
        """One forward-kinematics pass for everything an estimator needs: ``({foot: FootKinematics}, imu)``,
        where ``imu`` is a :class:`FootKinematics` of the IMU sensor frame in the base frame (``R_bf`` is
        ``R_bi`` including the config's mounting rotation, ``p_bf`` is ``p_bi`` m, ``J_bf`` its (6, nj)
        Jacobian wrt ``q_j`` with the same conventions as the feet's; nonzero only in the torso columns)."""
        return self.kinematic_model().compute(np.asarray(q_j, dtype=float), jacobians, imu=True)

    def sensor_poses(self, Q_j: np.ndarray) -> tuple[dict, tuple[np.ndarray, np.ndarray]]:
        """:meth:`sensor_kinematics` without Jacobians over many joint vectors ``Q_j`` (M, nj) at once:
        ``({foot: (R_bf (M,3,3), p_bf (M,3) m)}, (R_bi (M,3,3), p_bi (M,3) m))``, the same numbers, sample for
        sample, as M calls (one forward-kinematics pass per sample, only the sole and IMU frames placed)."""
        return self.kinematic_model().poses(np.asarray(Q_j, dtype=float))

    def imu_pose(self, q_j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Base-to-IMU transform ``(R_bi, p_bi)``: the IMU sensor frame (including the config's mounting
        rotation) in the base frame, for joint positions ``q_j``."""
        _, imu = self.kinematic_model().compute(np.asarray(q_j, dtype=float), False, imu=True, feet=False)
        return imu.R_bf, imu.p_bf

    def frame_pose_world(self, frame: str, q: np.ndarray) -> pin.SE3:
        """World pose of any frame for a full configuration ``q`` (nq,)."""
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        return self.data.oMf[self.model.getFrameId(frame)].copy()


class _KinModel:
    """Fixed-base model reduced to the joints that move the base, IMU and sole frames (see Robot.kinematic_model)."""

    def __init__(self, robot: "Robot"):
        cfg = robot.config
        full = pin.buildModelFromUrdf(str(cfg.resolve(cfg.urdf)))
        frames = [cfg.base_frame, cfg.imu_frame] + [f.sole_frame for f in cfg.feet.values()]
        add_frames(full, frames, cfg.frames, cfg.resolve(cfg.urdf))
        keep = set()
        for name in frames:
            j = full.frames[full.getFrameId(name)].parentJoint
            while j > 0:
                keep.add(j)
                j = full.parents[j]
        lock = [j for j in range(1, full.njoints) if j not in keep]
        self.model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
        self.data = self.model.createData()
        lookup = {n: i for i, n in enumerate(robot.joint_names)}
        names = list(self.model.names[1:])
        self.cols = np.asarray([lookup[n] for n in names], dtype=int)  # reduced q index -> q_j index
        self.nj = robot.nj
        self.q = pin.neutral(self.model)
        self.base_id = self.model.getFrameId(cfg.base_frame)
        self.imu_id = self.model.getFrameId(cfg.imu_frame)
        self.sole_ids = {k: self.model.getFrameId(f.sole_frame) for k, f in cfg.feet.items()}
        self.R_frame_imu = np.asarray(cfg.R_frame_imu, dtype=float)
        # the base frame is usually the root link (fixed in this model): then world == base frame
        self.base_fixed = self.model.frames[self.base_id].parentJoint == 0
        self._frame_ids = [self.imu_id] + list(self.sole_ids.values())

    def _frame(self, fid: int, jacobians: bool, R_post=None) -> "FootKinematics":
        d = self.data
        M = d.oMf[fid]
        R, p = M.rotation, M.translation
        J = None
        if jacobians:
            Jr = pin.getFrameJacobian(self.model, d, fid, pin.LOCAL_WORLD_ALIGNED)
            if not self.base_fixed:
                Mb = d.oMf[self.base_id]
                Jb = pin.getFrameJacobian(self.model, d, self.base_id, pin.LOCAL_WORLD_ALIGNED)
                Jlin = Jr[:3] - Jb[:3] + skew(p - Mb.translation) @ Jb[3:]
                Jr = np.vstack([Jlin, Jr[3:] - Jb[3:]])
            J = np.zeros((6, self.nj))
            J[:, self.cols] = Jr
        if not self.base_fixed:
            Mb = d.oMf[self.base_id]
            Rb = Mb.rotation
            p = Rb.T @ (p - Mb.translation)
            R = Rb.T @ R
            if J is not None:
                J[:3] = Rb.T @ J[:3]
                J[3:] = Rb.T @ J[3:]
        else:
            R, p = R.copy(), p.copy()
        if R_post is not None:
            R = R @ R_post
        return FootKinematics(R_bf=R, p_bf=p, J_bf=J)

    def chain(self):
        """The compiled forward kinematics of this model for the IMU frame and the soles (the frames of
        :meth:`sensor_frames`, same order and conventions): a :class:`serow_lcd.robot.chain.Chain`, or None
        when a joint is not a 1-DoF revolute or prismatic joint (then Pinocchio stays the only path). Built
        once; importing it loads numba."""
        if not hasattr(self, "_chain"):
            from .chain import Chain

            self._chain = Chain.from_model(self.model, self._frame_ids)
        return self._chain

    def sensor_frames(self, q_j: np.ndarray) -> tuple[tuple, tuple]:
        """Pinocchio's poses (4,4) and LOCAL_WORLD_ALIGNED Jacobians (6, nr) (reduced joints, :attr:`cols`)
        of the IMU frame (without the mounting rotation), then every sole, in the root frame (the base frame
        only when :attr:`base_fixed`): the hot path of the compiled leg kinematics."""
        m, d = self.model, self.data
        pin.computeJointJacobians(m, d, q_j[self.cols])
        fids = self._frame_ids
        return (tuple([pin.updateFramePlacement(m, d, f).homogeneous for f in fids]),
                tuple([pin.getFrameJacobian(m, d, f, pin.LOCAL_WORLD_ALIGNED) for f in fids]))

    def poses(self, Q_j: np.ndarray, block: int = 4096) -> tuple[dict, tuple[np.ndarray, np.ndarray]]:
        """Sole and IMU poses in the base frame for every row of ``Q_j`` (M, nj): see Robot.sensor_poses.
        The per-sample arithmetic is that of :meth:`_frame` without Jacobians."""
        if Q_j.ndim != 2 or Q_j.shape[1] != self.nj:
            raise ValueError(f"Q_j has shape {Q_j.shape}, expected (M, {self.nj})")
        M = len(Q_j)
        names = [None, *self.sole_ids]  # None: the IMU, then the soles (the order of _frame_ids)
        R_out = {k: np.empty((M, 3, 3)) for k in names}
        p_out = {k: np.empty((M, 3)) for k in names}
        chain = self.chain() if self.base_fixed and resolve_backend() == "numba" else None
        H = np.empty((min(M, block), len(names), 4, 4))  # one block of poses at a time: bounded memory
        for a in range(0, M, block):
            n = min(block, M - a)
            if chain is not None:  # compiled (robot.chain: Pinocchio's arithmetic)
                chain.poses(Q_j[a:a + n], self.cols, H[:n])
            else:
                self._pin_poses(Q_j[a:a + n, self.cols], H[:n])
            for i, name in enumerate(names):
                R_out[name][a:a + n] = H[:n, i, :3, :3] @ self.R_frame_imu if name is None else H[:n, i, :3, :3]
                p_out[name][a:a + n] = H[:n, i, :3, 3]
        feet = {k: (R_out[k], p_out[k]) for k in self.sole_ids}
        return feet, (R_out[None], p_out[None])

    def _pin_poses(self, Qr: np.ndarray, H: np.ndarray) -> None:
        """Pinocchio's poses (4,4) of the frames of :attr:`_frame_ids` in the base frame for every row of ``Qr``
        (the reduced joints, :attr:`cols`) into ``H`` (M, n_frames, 4, 4): :meth:`_frame`'s arithmetic without
        Jacobians."""
        m, d, fids = self.model, self.data, self._frame_ids
        for k in range(len(Qr)):
            pin.forwardKinematics(m, d, Qr[k])
            if self.base_fixed:
                for i, f in enumerate(fids):
                    H[k, i] = pin.updateFramePlacement(m, d, f).homogeneous
                continue
            Mb = pin.updateFramePlacement(m, d, self.base_id)  # into the base frame, as _frame does
            Rb, tb = Mb.rotation, Mb.translation
            for i, f in enumerate(fids):
                Mf = pin.updateFramePlacement(m, d, f)
                H[k, i, :3, :3] = Rb.T @ Mf.rotation
                H[k, i, :3, 3] = Rb.T @ (Mf.translation - tb)

    def compute(self, q_j: np.ndarray, jacobians: bool, imu: bool, feet: bool = True):
        if q_j.shape != (self.nj,):
            raise ValueError(f"q_j has shape {q_j.shape}, expected ({self.nj},)")
        q = q_j[self.cols]
        if jacobians:
            pin.computeJointJacobians(self.model, self.data, q)
        else:
            pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        out = {k: self._frame(fid, jacobians) for k, fid in self.sole_ids.items()} if feet else {}
        imu_k = self._frame(self.imu_id, jacobians, self.R_frame_imu) if imu else None
        return out, imu_k
