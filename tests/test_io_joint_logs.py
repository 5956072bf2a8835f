"""Joint log readers (csv, configs, rosbag, libfranka_csv): fixtures, the real MUKCa socket
configurations in ../shared/external, bags written at test time with rosbags, and bad input."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cobot_calib.config import JointsSource
from cobot_calib.errors import InputError
from cobot_calib.io.joint_logs import read_joint_log, read_joints
from conftest import assert_input_error

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "tests" / "fixtures" / "io"
MUKCA = ROOT.parent / "shared" / "external" / "mukca_sockets"
needs_real = pytest.mark.skipif(not MUKCA.is_dir(), reason=f"real MUKCa data not present ({MUKCA})")
PANDA = [f"joint{i}" for i in range(1, 8)]
AUBO = [f"joint{i}" for i in range(1, 7)]


def expect_error(path, match: list[str], fmt: str = "csv", **kw) -> InputError:
    return assert_input_error(lambda: read_joint_log(path, fmt, **kw), path, match)


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


# --------------------------------------------------------------------------- csv
def test_csv_reads_time_and_joints_by_name():
    log = read_joint_log(FIXTURES / "joints_time.csv", "csv", joints=PANDA)
    np.testing.assert_allclose(log.time, [0.0, 0.001, 0.002, 0.003])
    assert log.q.shape == (4, 7) and log.names == tuple(PANDA)
    np.testing.assert_allclose(log.q[:, 0], [0.0, 0.001, 0.002, 0.003])
    np.testing.assert_allclose(log.q[0], [0.0, -0.5, 0.0, -2.0, 0.0, 1.5, 0.8])   # gripper ignored


def test_csv_without_robot_returns_every_column():
    log = read_joint_log(FIXTURES / "joints_time.csv")
    assert log.names[-1] == "gripper" and log.q.shape == (4, 8)


def test_csv_column_order_follows_the_robot_not_the_file(tmp_path):
    path = write(tmp_path, "j.csv", "time,b,a\n0,2,1\n1,4,3\n")
    log = read_joint_log(path, joints=["a", "b"])
    np.testing.assert_array_equal(log.q, [[1, 2], [3, 4]])


def test_csv_log_names_map_to_robot_names(tmp_path):
    write(tmp_path, "j.csv", "time,panda_joint2,panda_joint1\n0,0.2,0.1\n")
    src = JointsSource(file="j.csv", names=["panda_joint1", "panda_joint2"])
    log = read_joints(src, tmp_path, ["joint1", "joint2"])
    assert log.names == ("joint1", "joint2")
    np.testing.assert_allclose(log.q, [[0.1, 0.2]])


def test_csv_missing_joint_column_suggests_joints_names(tmp_path):
    text = "time," + ",".join(f"panda_joint{i}" for i in range(1, 8)) + "\n0" + ",0" * 7 + "\n"
    path = write(tmp_path, "j.csv", text)
    expect_error(path, ["row 1", "'joint1'", "not in the header", "panda_joint1",
                        "joints.names: [panda_joint1", "key 'joints.names'"], joints=PANDA)


def test_csv_wrong_number_of_joints(tmp_path):
    text = "time," + ",".join(PANDA[:6]) + "\n0" + ",0" * 6 + "\n"
    path = write(tmp_path, "j.csv", text)
    expect_error(path, ["row 1", "'joint7' not in the header", "6 joint columns, the robot 7"],
                 joints=PANDA)
    assert read_joint_log(path).q.shape == (1, 6)
    with pytest.raises(InputError, match="joints.names lists 2 names"):
        read_joint_log(path, joints=PANDA, log_names=["a", "b"])


def test_csv_headerless_file_points_to_configs(tmp_path):
    path = write(tmp_path, "j.csv", "0.1,0.2\n0.3,0.4\n")
    expect_error(path, ["row 1", "first column of the header is not 'time'", "format 'configs'",
                        "time,<joint names>"])


def test_csv_nan_cell_named_by_row_and_column(tmp_path):
    path = write(tmp_path, "j.csv", "time,a,b\n0,1,2\n0.1,,2\n0.2,NaN,2\n")
    expect_error(path, ["row 3", "column 'a'", "2 in total", "a joint value in every cell"],
                 joints=["a", "b"])


def test_csv_non_numeric_cell(tmp_path):
    path = write(tmp_path, "j.csv", "time,a,b\n0,1,2\n0.1,1,two\n")
    err = expect_error(path, ["row 3", "column 'b'", "cell is not a number"])
    assert "two" not in str(err)                               # a message never quotes a cell


def test_csv_duplicated_timestamp_names_first_bad_row(tmp_path):
    path = write(tmp_path, "j.csv", "time,a\n0.0,1\n0.001,1\n0.001,1\n0.002,1\n0.002,1\n")
    expect_error(path, ["row 4", "column 'time'", "time is duplicated: 0.001 s after 0.001 s",
                        "strictly increasing"])


def test_csv_non_monotonic_timestamp(tmp_path):
    path = write(tmp_path, "j.csv", "time,a\n\n0.0,1\n0.002,1\n0.001,1\n")
    expect_error(path, ["row 5", "time goes backwards: 0.001 s after 0.002 s"])


def test_csv_degrees_rejected(tmp_path):
    path = write(tmp_path, "j.csv", "time,a\n0,10\n1,90\n")
    expect_error(path, ["row 3", "column 'a'", "90 is beyond ±4π", "degrees", "radians"])


def test_csv_truncated_last_row(tmp_path):
    text = (FIXTURES / "joints_time.csv").read_text()
    path = write(tmp_path, "j.csv", text[: text.rindex("-2.0")])
    expect_error(path, ["row 5", "row has 5 fields", "truncated", "9 fields"], joints=PANDA)


def test_csv_empty_file_and_header_only(tmp_path):
    expect_error(write(tmp_path, "e.csv", ""), ["file is empty"])
    expect_error(write(tmp_path, "h.csv", "time,a\n"), ["no samples"])


# --------------------------------------------------------------------------- configs
@needs_real
def test_real_mukca_panda_configurations():
    path = MUKCA / "panda_1" / "front" / "hole_0.csv"
    log = read_joint_log(path, "configs", joints=PANDA)
    assert log.time is None and log.q.shape == (30, 7) and log.names == tuple(PANDA)
    np.testing.assert_allclose(log.q[0, :2], [1.785763899444913205, 1.369027592525601689],
                               rtol=0, atol=0)


@needs_real
def test_real_mukca_every_socket_file_reads():
    files = sorted(MUKCA.glob("*/*/hole_[01].csv"))
    assert len(files) == 112
    counts = {}
    for f in files:
        log = read_joint_log(f, "configs")
        counts[f.parts[-3]] = log.q.shape[1]
        assert np.abs(log.q).max() < 2 * np.pi
    assert counts["panda_2"] == 7 and counts["kuka_14"] == 7 and counts["dinova_1"] == 6


@needs_real
def test_real_mukca_six_joint_file_for_a_seven_joint_robot():
    path = MUKCA / "dinova_1" / "front" / "hole_0.csv"
    expect_error(path, ["log has 6 joint columns", "7 joints"], "configs", joints=PANDA)


def test_configs_space_separated_savetxt():
    log = read_joint_log(FIXTURES / "joints_configs_spaces.txt", "configs", joints=PANDA)
    np.testing.assert_allclose(log.q[1], [0.2, -0.4, 0.1, -1.9, 0.1, 1.4, 0.7])


def test_configs_with_a_header_points_to_csv(tmp_path):
    path = write(tmp_path, "c.csv", "a,b\n1,2\n")
    expect_error(path, ["row 1", "column 'column 1'", "cell is not a number", "format 'csv'"],
                 "configs")


def test_configs_ragged_row(tmp_path):
    path = write(tmp_path, "c.csv", "1,2,3\n4,5\n6,7,8\n")
    expect_error(path, ["row 2", "row has 2 fields", "3 fields"], "configs")


# --------------------------------------------------------------------------- libfranka
@pytest.mark.parametrize("name", ["joints_libfranka_old.csv", "joints_libfranka_new.csv"])
def test_libfranka_both_header_styles(name):
    log = read_joint_log(FIXTURES / name, "libfranka_csv", joints=PANDA)
    assert log.q.shape[1] == 7 and log.names == tuple(PANDA)
    assert np.all(np.diff(log.time) == pytest.approx(0.001))                  # ms → s


def test_libfranka_values_and_time():
    log = read_joint_log(FIXTURES / "joints_libfranka_old.csv", "libfranka_csv")
    np.testing.assert_allclose(log.time, [1.043, 1.044, 1.045])
    np.testing.assert_allclose(log.q[2], [0.000126, -0.785396, 0, -2.35619, 0, 1.5708, 0.785398])
    assert log.names[0] == "state.q[0]"


def test_libfranka_wrong_joint_count():
    expect_error(FIXTURES / "joints_libfranka_new.csv", ["log has 7 joint columns", "6 joints"],
                 "libfranka_csv", joints=AUBO)


def test_libfranka_not_a_libfranka_log():
    expect_error(FIXTURES / "joints_time.csv", ["'state.q[0]'", "not in the header",
                                                "franka::logToCSV"], "libfranka_csv")


def test_libfranka_duplicated_ms(tmp_path):
    text = (FIXTURES / "joints_libfranka_new.csv").read_text().replace("20001,", "20000,")
    expect_error(write(tmp_path, "f.csv", text), ["row 3", "time is duplicated: 20 s after 20 s"],
                 "libfranka_csv")


def test_unknown_format():
    expect_error(FIXTURES / "joints_time.csv", ["unknown joint log format 'tsv'", "rosbag"], "tsv")


# --------------------------------------------------------------------------- rosbag
BAG_NAMES = [f"panda_joint{i}" for i in range(1, 8)]


def _write_bag(path: Path, kind: str, messages, topic: str = "/joint_states",
               other_topics: tuple = ()) -> Path:
    """Write JointState ``messages`` [(t_ns, stamp_s, names, positions)] with rosbags."""
    from rosbags.typesys import Stores, get_typestore
    if kind == "ros1":
        from rosbags.rosbag1 import Writer
        store, writer = get_typestore(Stores.ROS1_NOETIC), Writer(path)
        serialize = store.serialize_ros1
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer
        store = get_typestore(Stores.ROS2_HUMBLE)
        plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
        writer, serialize = Writer(path, version=9, storage_plugin=plugin), store.serialize_cdr
    T = store.types
    js = "sensor_msgs/msg/JointState"
    with writer:
        conn = writer.add_connection(topic, js, typestore=store)
        extra = [writer.add_connection(t, typ, typestore=store) for t, typ in other_topics]
        for t_ns, stamp, names, pos in messages:
            sec = int(stamp)
            header = T["std_msgs/msg/Header"](
                **({"seq": 0} if kind == "ros1" else {}),
                stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=round((stamp - sec) * 1e9)),
                frame_id="")
            msg = T[js](header=header, name=list(names), position=np.ascontiguousarray(pos, dtype=float),
                        velocity=np.zeros(0), effort=np.zeros(0))
            writer.write(conn, t_ns, serialize(msg, js))
        for c in extra:
            writer.write(c, 1, serialize(T["std_msgs/msg/String"](data="x"), "std_msgs/msg/String"))
    if kind == "mcap":
        return next(path.glob("*.mcap"))
    return path


def _messages(n=5, names=BAG_NAMES, t0=1700000000.0):
    return [(10**9 * (k + 1), t0 + 0.001 * k, names, 0.1 * np.arange(len(names)) + 0.01 * k)
            for k in range(n)]


@pytest.mark.parametrize("kind", ["ros1", "mcap", "folder"])
def test_rosbag_formats_read_by_name(tmp_path, kind):
    msgs = _messages()
    msgs[2] = (msgs[2][0], msgs[2][1], BAG_NAMES[::-1], msgs[2][3][::-1])   # other order
    path = _write_bag(tmp_path / ("x.bag" if kind == "ros1" else "bag"), kind, msgs)
    log = read_joint_log(path, "rosbag", joints=PANDA, log_names=BAG_NAMES)
    assert log.names == tuple(PANDA)
    np.testing.assert_allclose(log.time - 1700000000.0, 0.001 * np.arange(5), atol=1e-6)
    np.testing.assert_allclose(log.q[2], 0.1 * np.arange(7) + 0.02)
    np.testing.assert_allclose(log.q[:, 6], 0.6 + 0.01 * np.arange(5))


def test_rosbag_messages_without_the_joints_are_skipped(tmp_path):
    msgs = _messages(4)
    msgs.insert(2, (int(2.5e9), 1700000000.0015, ["finger1", "finger2"], [0.01, 0.01]))
    path = _write_bag(tmp_path / "bag", "folder", msgs)
    log = read_joint_log(path, "rosbag", log_names=BAG_NAMES)
    assert log.q.shape == (4, 7)


def test_rosbag_zero_stamps_fall_back_to_bag_time(tmp_path):
    msgs = [(t, 0.0, n, p) for t, _, n, p in _messages(3)]
    log = read_joint_log(_write_bag(tmp_path / "bag", "mcap", msgs), "rosbag")
    np.testing.assert_allclose(log.time, [1.0, 2.0, 3.0])


def test_rosbag_topic_option(tmp_path):
    _write_bag(tmp_path / "bag", "folder", _messages(3), topic="/franka/joint_states")
    src = JointsSource(file="bag", format="rosbag", topic="/franka/joint_states", names=BAG_NAMES)
    assert read_joints(src, tmp_path, PANDA).q.shape == (3, 7)


def test_rosbag_without_the_topic(tmp_path):
    path = _write_bag(tmp_path / "bag", "folder", _messages(3))
    expect_error(path, ["no topic '/robot/joint_states' in the bag", "/joint_states (sensor_msgs",
                        "key 'joints.topic'"], "rosbag", topic="/robot/joint_states")


def test_rosbag_topic_of_the_wrong_type(tmp_path):
    path = _write_bag(tmp_path / "bag", "folder", _messages(3),
                      other_topics=(("/chatter", "std_msgs/msg/String"),))
    expect_error(path, ["topic '/chatter' carries std_msgs/msg/String", "JointState"], "rosbag",
                 topic="/chatter")


def test_rosbag_without_any_joint_state(tmp_path):
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_HUMBLE)
    with Writer(tmp_path / "bag", version=9) as w:
        c = w.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
        w.write(c, 1, store.serialize_cdr(store.types["std_msgs/msg/String"](data="x"),
                                          "std_msgs/msg/String"))
    expect_error(tmp_path / "bag", ["no sensor_msgs/JointState topic in the bag", "/chatter",
                                    "key 'joints.topic'"], "rosbag")


def test_rosbag_two_joint_state_topics_need_a_topic(tmp_path):
    path = _write_bag(tmp_path / "bag", "folder", _messages(2),
                      other_topics=(("/gripper/joint_states", "sensor_msgs/msg/JointState"),))
    expect_error(path, ["several JointState topics", "/gripper/joint_states"], "rosbag")


def test_rosbag_joint_names_not_in_bag(tmp_path):
    path = _write_bag(tmp_path / "bag", "mcap", _messages(3))
    expect_error(path, ["no JointState message on '/joint_states' has all the joints",
                        "panda_joint1", "key 'joints.names'"], "rosbag", joints=PANDA)


def test_rosbag_non_monotonic_stamps_name_the_message(tmp_path):
    msgs = _messages(4)
    msgs[3] = (msgs[3][0], msgs[2][1] - 0.01, msgs[3][2], msgs[3][3])
    path = _write_bag(tmp_path / "bag", "folder", msgs)
    expect_error(path, ["key '/joint_states message 4'", "time goes backwards"], "rosbag")


def test_rosbag_wrong_joint_count(tmp_path):
    """A bag publishing six of the seven joints: no message can fill a Panda sample."""
    path = _write_bag(tmp_path / "bag", "folder", _messages(2, names=PANDA[:6]))
    expect_error(path, ["has all the joints", "names seen: joint1, joint2, joint3, joint4, "
                        "joint5, joint6", "joints joint1, joint2"], "rosbag", joints=PANDA)


def test_rosbag_missing_path(tmp_path):
    expect_error(tmp_path / "nothing.bag", ["bag not found"], "rosbag")


def test_rosbag_not_a_bag(tmp_path):
    path = write(tmp_path, "x.bag", "hello")
    expect_error(path, ["cannot read the bag"], "rosbag")


def test_rosbag_folder_without_metadata(tmp_path):
    (tmp_path / "bag").mkdir()
    expect_error(tmp_path / "bag", ["cannot read the bag", "metadata"], "rosbag")
