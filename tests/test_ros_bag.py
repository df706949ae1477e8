"""``agninav ros bag``: perception on bags the tests write, read back with an independent reader (mcap-ros2)."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from agninav.cli import main
from agninav.config import CalibratedCamera, PinholeCamera, load_robot
from agninav.data.sample import render_sample_frame
from agninav.errors import DatasetError

pytest.importorskip("rosbags")
W, H = 168, 126


def write_camera_bag(path, *, storage="mcap", bad=()):
    """Five rgb8 frames of the sample room from DMR4's camera at 168x126, CameraInfo and Imu at 10 Hz.

    ``bad`` holds frame indices to spoil: ``encoding`` (yuv422), ``size`` (a smaller image), ``imu`` (NaN).
    """
    from rosbags.rosbag2 import StoragePlugin, Writer

    from agninav.ros.messages import camera_info_message, image_message, imu_message, typestore

    ts = typestore()
    t = ts.types
    robot = load_robot("dmr4")
    k = PinholeCamera.from_hfov(W, H, math.radians(80))
    camera = CalibratedCamera(k, robot.camera.mount)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=8, storage_plugin=plugin) as w:
        rgb_c = w.add_connection("/camera/image_raw", "sensor_msgs/msg/Image", typestore=ts)
        info_c = w.add_connection("/camera/camera_info", "sensor_msgs/msg/CameraInfo", typestore=ts)
        imu_c = w.add_connection("/imu", "sensor_msgs/msg/Imu", typestore=ts)
        info = camera_info_message(ts, k, 0, "camera_optical")
        w.write(info_c, 1, ts.serialize_cdr(info, "sensor_msgs/msg/CameraInfo"))
        for i in range(5):
            stamp = (10 + i) * 100_000_000
            q = (math.nan,) * 4 if "imu" in bad and i == 2 else (0.0, 0.0, 0.0, 1.0)
            imu = imu_message(ts, q, stamp)
            w.write(imu_c, stamp, ts.serialize_cdr(imu, "sensor_msgs/msg/Imu"))
            rgb = render_sample_frame(camera, frame_id=f"f{i}", seed=i).rgb
            if "size" in bad and i == 1:
                rgb = rgb[:100, :120]
            msg = image_message(ts, rgb, stamp, "camera_optical")
            if "encoding" in bad and i == 3:
                msg = t["sensor_msgs/msg/Image"](**{**msg.__dict__, "encoding": "yuv422"})
            w.write(rgb_c, stamp + 1000, ts.serialize_cdr(msg, "sensor_msgs/msg/Image"))


def _read_mcap(path) -> dict[str, list]:
    """Every message of an MCAP file by topic, decoded by mcap-ros2-support (an independent reader)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    messages: dict[str, list] = {}
    with open(path, "rb") as f:
        for _, channel, _, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            messages.setdefault(channel.topic, []).append(msg)
    return messages


def _read_db3(path) -> dict[str, list]:
    """Every message of a rosbag2 sqlite3 file by topic: Python's sqlite3 for the tables, mcap-ros2-support's
    CDR decoder for the messages (no rosbags)."""
    import sqlite3

    from mcap_ros2._dynamic import generate_dynamic

    db = sqlite3.connect(path)
    try:
        defs = dict(db.execute("SELECT topic_type, encoded_message_definition FROM message_definitions"))
        topics = {i: (name, kind) for i, name, kind in db.execute("SELECT id, name, type FROM topics")}
        messages: dict[str, list] = {}
        for topic_id, data in db.execute("SELECT topic_id, data FROM messages ORDER BY timestamp"):
            name, kind = topics[topic_id]
            decode = generate_dynamic(kind, defs[kind])[kind]
            messages.setdefault(name, []).append(decode(data))
    finally:
        db.close()
    return messages


@pytest.mark.parametrize(
    ("storage", "distro", "written", "version"),
    [("mcap", "humble", "out.db3", 8), ("sqlite3", "jazzy", "out.mcap", 9)],
    ids=["mcap-to-humble", "sqlite3-to-jazzy"],
)
def test_bag_gets_scans_and_debug_images_beside_its_inputs(tmp_path, storage, distro, written, version, capsys):
    import yaml

    write_camera_bag(tmp_path / "in", storage=storage)
    argv = ["ros", "bag", str(tmp_path / "in"), "--out", str(tmp_path / "out"), "--robot", "dmr4"]
    argv += ["--image-topic", "/camera/image_raw", "--info-topic", "/camera/camera_info", "--imu-topic", "/imu"]
    assert main([*argv, "--distro", distro]) == 0
    out = capsys.readouterr().out
    assert "wrote 5 scans" in out and f"out/{written}" in out
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["metadata.yaml", written]  # not the staging name
    info = yaml.safe_load((tmp_path / "out" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == version and info["relative_file_paths"] == [written]
    assert info["storage_identifier"] == ("sqlite3" if distro == "humble" else "mcap")
    qos = [t["topic_metadata"]["offered_qos_profiles"] for t in info["topics_with_message_count"]]
    # rosbag2 before version 9 (Humble, Iron) decodes offered_qos_profiles as a string; version 9 writes a list.
    assert all(isinstance(q, str if version == 8 else list) for q in qos), qos
    read = _read_db3 if written.endswith(".db3") else _read_mcap
    messages = read(tmp_path / "out" / written)
    assert {k: len(v) for k, v in messages.items()} == {
        "/camera/image_raw": 5,
        "/camera/camera_info": 1,
        "/imu": 5,
        "/scan": 5,
        "/agninav/debug_image": 5,
    }
    scan, image = messages["/scan"][0], messages["/camera/image_raw"][0]
    assert scan.header.frame_id == "base_link" and scan.header.stamp.nanosec == image.header.stamp.nanosec
    assert len(scan.ranges) == 168 and scan.angle_min < 0 < scan.angle_max
    assert math.degrees(scan.angle_max - scan.angle_min) == pytest.approx(80, abs=3)
    assert np.isfinite(np.asarray(scan.ranges)).any()  # the sample room's table and walls are in view
    debug = messages["/agninav/debug_image"][0]
    assert (debug.width, debug.height, debug.encoding) == (168, 126, "rgb8")


def _process(src, out, **options):
    """``process_bag`` of the built-in model for DMR4's camera on ``/camera/image_raw`` (``options`` override)."""
    from agninav.perception.predict import I2SPredictor
    from agninav.ros.bag import process_bag

    options = {"image_topic": "/camera/image_raw", **options}
    return process_bag(src, out, robot=load_robot("dmr4"), predictor=I2SPredictor.load("default"), **options)


def test_the_distro_choices_of_the_cli_are_the_bag_formats(tmp_path):
    from agninav.cli import build_parser
    from agninav.errors import ConfigError
    from agninav.ros.bag import BAG_FORMATS, DEFAULT_DISTRO

    args = build_parser().parse_args(["ros", "bag", "in", "--out", "out", "--image-topic", "/i"])
    assert args.distro == DEFAULT_DISTRO
    for distro in BAG_FORMATS:
        assert build_parser().parse_args(["ros", "bag", "in", "--out", "o", "--image-topic", "/i", "--distro", distro])
    with pytest.raises(SystemExit):
        build_parser().parse_args(["ros", "bag", "in", "--out", "o", "--image-topic", "/i", "--distro", "foxy"])
    write_camera_bag(tmp_path / "in")
    with pytest.raises(ConfigError, match="'foxy'.*humble"):
        _process(tmp_path / "in", tmp_path / "out", distro="foxy")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in"]


def test_unusable_images_are_counted_and_the_rest_processed(tmp_path):
    write_camera_bag(tmp_path / "in", bad=("encoding", "size", "imu"))
    report = _process(
        tmp_path / "in",
        tmp_path / "out",
        info_topic="/camera/camera_info",
        imu_topic="/imu",
        progress=False,
    )
    assert report.scans == 2 and sum(report.skipped.values()) == 3
    reasons = " ".join(report.skipped)
    assert "yuv422" in reasons and "shape (100, 120)" in reasons and "non-finite IMU" in reasons
    with pytest.raises(DatasetError, match="no topic.*the bag has"):
        _process(tmp_path / "in", tmp_path / "out2", image_topic="/camera/color")
    assert not (tmp_path / "out2").exists() and not (tmp_path / ".out2.partial").exists()


def _bag_argv(tmp_path, *extra):
    return ["ros", "bag", str(tmp_path / "in"), "--out", str(tmp_path / "out"), "--robot", "dmr4", *extra]


def test_a_damaged_bag_or_a_topic_of_the_wrong_type_is_one_line_and_writes_nothing(tmp_path, capsys):
    write_camera_bag(tmp_path / "in")
    argv = _bag_argv(tmp_path, "--image-topic", "/camera/camera_info")
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "--image-topic /camera/camera_info carries sensor_msgs/msg/CameraInfo, not sensor_msgs/msg/Image" in err
    mcap = next((tmp_path / "in").glob("*.mcap"))
    data = bytearray(mcap.read_bytes())
    # MCAP: magic (8), header record, then a chunk (opcode 6): times and sizes (28 bytes), the compression's name
    # (4-byte length + text), the records' length (8); the first record inside: opcode (1), its length (8).
    chunk = 8 + 9 + struct.unpack_from("<Q", data, 9)[0]
    assert data[chunk] == 6
    name = struct.unpack_from("<I", data, chunk + 9 + 28)[0]
    first = chunk + 9 + 28 + 4 + name + 8
    data[first + 1 : first + 9] = b"\xff" * 8  # a record length no reader can follow
    mcap.write_bytes(bytes(data))
    argv = _bag_argv(tmp_path, "--image-topic", "/camera/image_raw", "--info-topic", "/camera/camera_info")
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and "in: damaged bag, stopped reading in.mcap" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in"]  # no output, no staging folder


@pytest.mark.parametrize("damage", ["length", "huge", "text", "offset"])
def test_a_damaged_summary_section_is_one_line_naming_the_file_and_writes_nothing(tmp_path, capsys, damage):
    write_camera_bag(tmp_path / "in")
    mcap = next((tmp_path / "in").glob("*.mcap"))
    data = bytearray(mcap.read_bytes())
    # MCAP ends with the footer record (opcode 2, length 8, summary start, summary offset start, CRC) and the magic.
    footer = len(data) - 8 - (1 + 8 + 20)
    assert data[footer] == 2
    summary = struct.unpack_from("<Q", data, footer + 9)[0]
    if damage == "length":  # the first summary record's length (rosbags: OverflowError)
        data[summary + 1 : summary + 9] = b"\xff" * 8
    elif damage == "huge":  # its opcode and length flipped (rosbags: MemoryError, without a message)
        data[summary : summary + 8] = bytes(b ^ 0xFF for b in data[summary : summary + 8])
    elif damage == "text":  # bytes inside a summary record: undecodable names
        data[summary + 20 : summary + 28] = bytes(b ^ 0xFF for b in data[summary + 20 : summary + 28])
    else:  # the footer points past the end of the file
        struct.pack_into("<Q", data, footer + 9, len(data) + 100)
    mcap.write_bytes(bytes(data))
    argv = _bag_argv(tmp_path, "--image-topic", "/camera/image_raw")
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert "cannot open the bag (" in err and "()" not in err and mcap.name in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in"]  # no output, no staging folder


def test_topics_of_types_of_their_own_and_their_qos_are_copied(tmp_path):
    """A type the typestore does not know (defined in the bag) is copied with its definition, and every topic
    keeps its offered QoS (a latched topic must replay latched)."""
    import yaml
    from rosbags.highlevel import AnyReader
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_types_from_msg

    from agninav.ros.messages import typestore

    write_camera_bag(tmp_path / "cam")
    ts = typestore()
    ts.register(get_types_from_msg("int32 wheel_ticks\nstring note\n", "my_robot_msgs/msg/Odo"))
    zero = QosTime(0, 0)
    latched = Qos(
        QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, zero, zero,
        QosLiveliness.AUTOMATIC, zero, False,
    )  # fmt: skip
    with AnyReader([tmp_path / "cam"]) as r, Writer(tmp_path / "in", version=8, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {c.id: w.add_connection(c.topic, c.msgtype, typestore=ts) for c in r.connections}
        odo = w.add_connection("/odo", "my_robot_msgs/msg/Odo", typestore=ts, offered_qos_profiles=[latched])
        for c, t, raw in r.messages():
            w.write(conns[c.id], t, raw)
        w.write(odo, 2_000, ts.serialize_cdr(ts.types["my_robot_msgs/msg/Odo"](wheel_ticks=42, note="x"), odo.msgtype))
    report = _process(
        tmp_path / "in",
        tmp_path / "out",
        info_topic="/camera/camera_info",
        progress=False,
        distro="iron",  # MCAP: read back below with an independent reader
    )
    assert report.scans == 5 and report.copied == 5 + 1 + 5 + 1 and not report.not_copied
    ((msg,),) = [v for k, v in _read_mcap(tmp_path / "out" / "out.mcap").items() if k == "/odo"]
    assert (msg.wheel_ticks, msg.note) == (42, "x")
    info = yaml.safe_load((tmp_path / "out" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    (odo_meta,) = [
        t["topic_metadata"] for t in info["topics_with_message_count"] if t["topic_metadata"]["name"] == "/odo"
    ]
    (qos,) = yaml.safe_load(odo_meta["offered_qos_profiles"])  # version 8: a YAML string
    assert qos["durability"] == QosDurability.TRANSIENT_LOCAL.value and qos["depth"] == 1


def test_a_topic_whose_type_the_bag_does_not_define_is_left_out_and_said_so(tmp_path, capsys):
    import sqlite3

    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_types_from_msg

    from agninav.ros.messages import typestore

    write_camera_bag(tmp_path / "cam")
    ts = typestore()
    ts.register(get_types_from_msg("int32 wheel_ticks\n", "my_robot_msgs/msg/Odo"))
    with (
        AnyReader([tmp_path / "cam"]) as r,
        Writer(tmp_path / "in", version=8, storage_plugin=StoragePlugin.SQLITE3) as w,
    ):
        conns = {c.id: w.add_connection(c.topic, c.msgtype, typestore=ts) for c in r.connections}
        odo = w.add_connection("/odo", "my_robot_msgs/msg/Odo", typestore=ts)
        for c, t, raw in r.messages():
            w.write(conns[c.id], t, raw)
        w.write(odo, 2_000, ts.serialize_cdr(ts.types["my_robot_msgs/msg/Odo"](wheel_ticks=1), odo.msgtype))
    db = sqlite3.connect(tmp_path / "in" / "in.db3")  # as in a bag recorded without message definitions
    db.execute("DELETE FROM message_definitions WHERE topic_type = 'my_robot_msgs/msg/Odo'")
    db.commit()
    db.close()
    argv = _bag_argv(tmp_path, "--image-topic", "/camera/image_raw", "--info-topic", "/camera/camera_info", "-q")
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "copied 11 input messages" in out and "not copied: /odo (my_robot_msgs/msg/Odo" in out, out
    assert set(_read_db3(tmp_path / "out" / "out.db3")) == {
        "/camera/image_raw",
        "/camera/camera_info",
        "/imu",
        "/scan",
        "/agninav/debug_image",
    }
