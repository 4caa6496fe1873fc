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

from .errors import ConfigError
from .geometry.frames import GRAVITY_M_S2
from .geometry.so3 import skew

CONFIG_DIR = Path(__file__).parent / "configs" / "robots"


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
        R = np.asarray(raw["imu"].get("R_frame_imu", np.eye(3)), dtype=float)
        if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
            raise ConfigError(f"{p}: imu.R_frame_imu is not a 3x3 rotation matrix")
        return cls(name=raw["name"], urdf=raw["urdf"], srdf=raw.get("srdf"), base_frame=raw["base_frame"],
                   imu_frame=raw["imu"]["frame"], R_frame_imu=R, feet=feet, topics=raw["topics"],
                   joint_map=raw.get("joint_map") or {}, noise=raw.get("noise") or {},
                   contact=raw.get("contact") or {}, reference_posture=raw.get("reference_posture"),
                   source=str(p))

    def resolve(self, rel: str) -> Path:
        """A model file path: absolute, relative to the config file, or inside example-robot-data."""
        p = Path(rel)
        if p.is_absolute():
            return p
        near = Path(self.source).parent / p
        if self.source and near.is_file():
            return near
        return model_dir() / p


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
        if not urdf.is_file():
            raise ConfigError(f"{cfg.source}: URDF not found: {urdf}")
        self.model = pin.buildModelFromUrdf(str(urdf), pin.JointModelFreeFlyer())
        self.data = self.model.createData()
        for frame in [cfg.base_frame, cfg.imu_frame] + [f.sole_frame for f in cfg.feet.values()] + \
                [f.ft_frame for f in cfg.feet.values()] + [f.imu_frame for f in cfg.feet.values() if f.imu_frame]:
            if not self.model.existFrame(frame):
                raise ConfigError(f"{cfg.source}: frame '{frame}' is not in {urdf.name}")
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
            pin.loadReferenceConfigurations(self.model, str(srdf), False)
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
        """Joints on the chains from the base to every sole, F/T and IMU frame: a log must carry them."""
        need = set()
        frames = [self.config.imu_frame] + [f.sole_frame for f in self.config.feet.values()]
        for fr in frames:
            jid = self.model.frames[self.model.getFrameId(fr)].parentJoint
            for j in self.model.supports[jid]:
                if j >= 2:
                    need.add(self.model.names[j])
        return [n for n in self.joint_names if n in need]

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
    def _kin(self) -> "_KinModel":
        km = getattr(self, "_kin_model", None)
        if km is None:
            km = self._kin_model = _KinModel(self)
        return km

    def kinematic_joint_indices(self) -> np.ndarray:
        """Indices (into :attr:`joint_names`) of the joints that move the base, IMU and sole frames relative
        to each other: the joints the estimator's kinematics read."""
        return self._kin().cols.copy()

    def foot_kinematics(self, q_j: np.ndarray, jacobians: bool = True) -> dict:
        """Every foot's sole pose in the base frame (and its Jacobian wrt ``q_j``): ``{foot: FootKinematics}``."""
        feet, _ = self._kin().compute(np.asarray(q_j, dtype=float), jacobians, imu=False)
        return feet

    def sensor_kinematics(self, q_j: np.ndarray, jacobians: bool = True) -> tuple[dict, "FootKinematics"]:
        """One forward-kinematics pass for everything an estimator needs: ``({foot: FootKinematics}, imu)``,
        where ``imu`` is a :class:`FootKinematics` of the IMU sensor frame in the base frame (``R_bf`` is
        ``R_bi`` including the config's mounting rotation, ``p_bf`` is ``p_bi`` m, ``J_bf`` its (6, nj)
        Jacobian wrt ``q_j`` with the same conventions as the feet's; nonzero only in the torso columns)."""
        return self._kin().compute(np.asarray(q_j, dtype=float), jacobians, imu=True)

    def imu_pose(self, q_j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Base-to-IMU transform ``(R_bi, p_bi)``: the IMU sensor frame (including the config's mounting
        rotation) in the base frame, for joint positions ``q_j``."""
        _, imu = self._kin().compute(np.asarray(q_j, dtype=float), False, imu=True, feet=False)
        return imu.R_bf, imu.p_bf

    def frame_pose_world(self, frame: str, q: np.ndarray) -> pin.SE3:
        """World pose of any frame for a full configuration ``q`` (nq,)."""
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        return self.data.oMf[self.model.getFrameId(frame)].copy()


class _KinModel:
    """Fixed-base model reduced to the joints that move the base, IMU and sole frames (see Robot._kin)."""

    def __init__(self, robot: "Robot"):
        cfg = robot.config
        full = pin.buildModelFromUrdf(str(cfg.resolve(cfg.urdf)))
        frames = [cfg.base_frame, cfg.imu_frame] + [f.sole_frame for f in cfg.feet.values()]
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

    def sensor_frames(self, q_j: np.ndarray) -> tuple[tuple, tuple]:
        """Pinocchio's poses (4,4) and LOCAL_WORLD_ALIGNED Jacobians (6, nr) (reduced joints, :attr:`cols`)
        of the IMU frame (without the mounting rotation), then every sole, in the root frame (the base frame
        only when :attr:`base_fixed`): the hot path of the compiled leg kinematics."""
        m, d = self.model, self.data
        pin.computeJointJacobians(m, d, q_j[self.cols])
        fids = self._frame_ids
        return (tuple([pin.updateFramePlacement(m, d, f).homogeneous for f in fids]),
                tuple([pin.getFrameJacobian(m, d, f, pin.LOCAL_WORLD_ALIGNED) for f in fids]))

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
