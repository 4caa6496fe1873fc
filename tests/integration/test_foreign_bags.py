"""Issue #12: bags written by other tools (plain rosbags, not our writer) with other standard message types read
and run. Built from the first 3 s of the bundled log's streams."""
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from plainbag import plain_topics, typestore, write_plain_bag

from serow_lcd.cli import main
from serow_lcd.io import read_log, write_log

BUNDLED = Path(__file__).resolve().parents[2] / "data" / "talos_mixed_friction_20s.bag"
ACCURACY = ("position_rmse_m", "orientation_rmse_deg", "ate_m", "rpe_1s_m", "distance_m", "drift_pct")


@pytest.fixture(scope="module")
def walk():
    log = read_log(BUNDLED)
    t0 = log.time_span_ns()[0]
    return log.between(t0, t0 + 3_000_000_000)


def _run(capfd, bag, out, *extra):
    rc = main(["run", str(bag), "--contact", "truth", "--out", str(out), *extra])
    printed, err = capfd.readouterr()
    assert rc == 0, err
    return json.loads((out / "metrics.json").read_text()), printed, err


def _same_accuracy(a: dict, b: dict) -> None:
    for k in ACCURACY:
        assert json.dumps(a[k]) == json.dumps(b[k]), k


def test_plain_ros1_bag_with_uint8_labels_and_posestamped_ground_truth_runs(walk, tmp_path, capfd):
    """No mocap: the run is scored against the PoseStamped ground truth, with the UInt8 labels as the contact
    source; the result is the one of the same streams written by serow-lcd (Vector3Stamped, Odometry)."""
    plain = write_plain_bag(tmp_path / "plain.bag", plain_topics(walk, True), True)
    back = read_log(plain)
    assert back.mocap is None and "warnings" not in back.meta
    for foot, lab in walk.labels.items():
        assert np.array_equal(back.labels[foot].t_ns, lab.t_ns) and np.array_equal(back.labels[foot].label, lab.label)
    gt, ref = back.ground_truth, walk.ground_truth
    assert np.array_equal(gt.p_wb, ref.p_wb) and np.array_equal(gt.quat_wb, ref.quat_wb)
    # the twist PoseStamped lacks comes from finite differences of the 500 Hz poses: RMS error within 2 % (linear)
    # and 10 % (angular: the foot impacts shake the base) of the simulator's RMS
    for got, want, tol in ((gt.v_wb, ref.v_wb, 0.02), (gt.omega_b, ref.omega_b, 0.1)):
        assert np.sqrt(np.mean((got - want) ** 2)) < tol * np.sqrt(np.mean(want ** 2))

    m, printed, err = _run(capfd, plain, tmp_path / "plain")
    assert m["reference"] == "ground_truth" and "against ground truth" in printed and err == ""
    assert m["ate_m"]["initial"] < 0.01
    ours = write_log(dataclasses.replace(walk, mocap=None), tmp_path / "ours.bag")
    _same_accuracy(m, _run(capfd, ours, tmp_path / "ours")[0])


def test_plain_mcap_bag_with_bool_labels_transform_truth_and_covariance_mocap(walk, tmp_path, capfd):
    topics = plain_topics(walk, False, label_type="std_msgs/msg/Bool", truth_type="geometry_msgs/msg/TransformStamped",
                          mocap_type="geometry_msgs/msg/PoseWithCovarianceStamped")
    plain = write_plain_bag(tmp_path / "plain", topics, False)
    back = read_log(plain)
    assert back.mocap.equals(walk.mocap) and np.array_equal(back.ground_truth.p_wb, walk.ground_truth.p_wb)
    for foot, lab in walk.labels.items():  # Bool: true (in contact) is stable; false is no contact
        assert np.array_equal(back.labels[foot].label == 0, lab.label == 0)
    m, _printed, err = _run(capfd, plain, tmp_path / "plain-out")
    assert m["reference"] == "mocap" and err == ""
    # the truth source only asks whether the label is 0: the same run as on our own bag of these streams
    _same_accuracy(m, _run(capfd, write_log(walk, tmp_path / "ours.mcap"), tmp_path / "ours")[0])


def test_optional_topic_of_an_odd_type_warns_once_and_the_run_goes_on(walk, tmp_path, capfd):
    topics = plain_topics(walk, True)
    String = typestore(True).types["std_msgs/msg/String"]
    topics["/mocap/base_pose"] = ("std_msgs/msg/String", [(t, String(data="pose")) for t in walk.mocap.t_ns])
    bag = write_plain_bag(tmp_path / "odd.bag", topics, True)
    m, _printed, err = _run(capfd, bag, tmp_path / "odd")
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("warning: ") and "Traceback" not in err
    assert "/mocap/base_pose" in lines[0] and "std_msgs/msg/String" in lines[0] and "skipped" in lines[0]
    assert m["reference"] == "ground_truth"
    assert json.loads((tmp_path / "odd" / "run.json").read_text())["warnings"] == [lines[0][len("warning: "):]]
    assert main(["info", str(bag), "--json"]) == 0
    out, err = capfd.readouterr()
    info = json.loads(out)
    assert err == lines[0] + "\n" and info["optional_streams"]["mocap"] is False
    assert info["topics"]["/mocap/base_pose"]["role"] == "mocap (not read)"
    assert info["meta"]["warnings"] == [lines[0][len("warning: "):]]


def test_required_topic_of_another_type_is_a_one_line_error(walk, tmp_path, capfd):
    topics = plain_topics(walk, True, truth_type="geometry_msgs/msg/PoseStamped")
    topics["/joint_states"] = topics.pop("/ground_truth/base_odom")
    bag = write_plain_bag(tmp_path / "bad.bag", topics, True)
    assert main(["run", str(bag), "--contact", "truth"]) == 2
    err = capfd.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1
    assert f"{bag}: topic /joint_states has message type geometry_msgs/msg/PoseStamped, expected " \
           "sensor_msgs/msg/JointState" in err
