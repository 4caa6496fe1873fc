"""The compiled forward kinematics (serow_lcd.robot.chain) against Pinocchio: frame poses and LOCAL_WORLD_ALIGNED
Jacobians on the robots' reduced models and on a hand-built tree with every supported joint type; the models it
must refuse."""
import numpy as np
import pinocchio as pin
import pytest

from serow_lcd.robot import Robot

pytest.importorskip("numba")
from serow_lcd.robot.chain import Chain  # noqa: E402  (numba needed)


def _pinocchio(model, frame_ids, q):
    data = model.createData()
    pin.computeJointJacobians(model, data, q)
    H = [pin.updateFramePlacement(model, data, f).homogeneous for f in frame_ids]
    J = [pin.getFrameJacobian(model, data, f, pin.LOCAL_WORLD_ALIGNED) for f in frame_ids]
    return np.array(H), np.array(J)


def _check(model, frame_ids, rng, n=50, tol=1e-12):
    ch = Chain.from_model(model, frame_ids)
    assert ch is not None and ch.nv == model.nv and ch.n_frames == len(frame_ids)
    for _ in range(n):
        q = rng.uniform(-3.0, 3.0, model.nq)
        H0, J0 = _pinocchio(model, frame_ids, q)
        H, J = ch.compute(q)
        assert np.abs(H - H0).max() < tol and np.abs(J - J0).max() < tol


@pytest.mark.parametrize("name", ["talos", "icub", "icub_genova04"])
def test_robot_models_match_pinocchio(name):
    km = Robot(name).kinematic_model()
    assert km.chain() is km.chain()  # built once
    _check(km.model, km._frame_ids, np.random.default_rng(0))


def _tree():
    """A fixed-base tree with every joint type the chain takes: RX/RY/RZ, an unaligned revolute, PX/PY/PZ and an
    unaligned prismatic, on two branches, with frames on joints of both branches and one on the root."""
    rng = np.random.default_rng(5)
    m = pin.Model()

    def placement():
        return pin.SE3(pin.exp3(rng.normal(0, 0.7, 3)), rng.normal(0, 0.3, 3))

    def unit():
        a = rng.normal(size=3)
        return a / np.linalg.norm(a)

    joints = [pin.JointModelRX(), pin.JointModelPY(), pin.JointModelRevoluteUnaligned(*unit()), pin.JointModelRZ(),
              pin.JointModelPrismaticUnaligned(*unit()), pin.JointModelRY(), pin.JointModelPX(), pin.JointModelPZ()]
    parents = [0, 1, 2, 3, 0, 5, 6, 2]  # two branches from the root; the last joint branches off joint 2
    for i, (j, p) in enumerate(zip(joints, parents)):
        jid = m.addJoint(p, j, placement(), f"j{i}")
        m.appendBodyToJoint(jid, pin.Inertia.Random(), pin.SE3.Identity())
    fids = []
    for name, jid in [("tip_a", 4), ("tip_b", 7), ("mid", 2), ("side", 8), ("root_frame", 0)]:
        fids.append(m.addFrame(pin.Frame(name, jid, 0, placement(), pin.FrameType.OP_FRAME)))
    return m, fids


def test_every_joint_type_matches_pinocchio():
    m, fids = _tree()
    _check(m, fids, np.random.default_rng(1), n=100)
    H, J = Chain.from_model(m, fids).compute(np.zeros(m.nq))
    assert np.array_equal(J[-1], np.zeros((6, m.nv)))  # a frame on the root moves with no joint


def test_models_it_cannot_hold_are_refused():
    robot = Robot("talos")
    ids = robot.kinematic_model()._frame_ids
    assert Chain.from_model(robot.model, []) is None  # the full model's free-flyer root (nq 7, nv 6)
    m = pin.Model()
    m.addJoint(0, pin.JointModelRUBZ(), pin.SE3.Identity(), "continuous")  # nq 2 (cos, sin), nv 1
    assert Chain.from_model(m, []) is None
    m = pin.Model()
    m.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    assert Chain.from_model(m, []) is None
    assert Chain.from_model(robot.kinematic_model().model, ids) is not None
