"""Importing real recordings: image folders and rosbag2 bags the tests write themselves."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest
import yaml

from agninav.config import CalibratedCamera, CameraMount, to_dict
from agninav.data.floor import fit_floor, floor_mask
from agninav.data.format import Dataset, depth_for_labels, depth_to_millimetres
from agninav.data.importers import import_bag, import_folder
from agninav.data.poses import attitude_from_rotation, quaternion_matrix, up_vector
from agninav.data.sample import SAMPLE_SCENE, Box, ray_cast
from agninav.errors import DatasetError
from agninav.geometry import OPTICAL_TO_BASE, attitude_matrix
from agninav.labels import UNKNOWN, column_min
from conftest import small_camera

CAM = small_camera(0.6, width=80, height=60)


def recording(n: int = 4, pitch: float = 0.0):
    """(rgb, depth metres, true floor mask) of the sample room from a few poses."""
    frames = []
    for i in range(n):
        cam = small_camera(0.6, width=80, height=60, pitch=pitch, x_cam=0.1 * i)
        depth, hit, _ = ray_cast(cam)
        depth = np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)
        rgb = np.dstack([(hit * 37 % 255).astype(np.uint8)] * 3)
        frames.append((rgb, depth, hit == 0))
    return frames


def test_floor_fit_recovers_the_floor_and_a_pitched_camera():
    for pitch in (0.0, 0.1):
        (_, depth, truth), *_ = recording(1, pitch)
        cam = small_camera(0.6, width=80, height=60, pitch=pitch)
        fit = fit_floor(depth, cam)
        assert fit.fitted and fit.offset == pytest.approx(0.6, abs=0.01)
        mask = floor_mask(depth, cam, fit)
        assert (mask == truth).mean() > 0.97
    # A camera height far from the truth finds no plane and falls back to the nominal one.
    wrong = small_camera(1.2, width=80, height=60)
    assert not fit_floor(depth, wrong, height_tolerance_m=0.1).fitted


def write_calibration(path, depth_scale=1000.0):
    path.write_text(
        yaml.safe_dump(
            {
                "intrinsics": to_dict(CAM.intrinsics),
                "mount": to_dict(CAM.mount),
                "depth_scale": depth_scale,
                "distortion": [0.0, 0.0, 0.0, 0.0],
            }
        )
    )


def test_plain_pairs_folder(tmp_path):
    src = tmp_path / "rec"
    (src / "rgb").mkdir(parents=True)
    (src / "depth").mkdir()
    frames = recording()
    for i, (rgb, depth, _) in enumerate(frames):
        cv2.imwrite(str(src / "rgb" / f"{i:03d}.png"), rgb)
        cv2.imwrite(str(src / "depth" / f"{i:03d}.png"), depth_to_millimetres(depth))
    (src / "rgb" / "004.png").write_bytes(b"not an image")
    (src / "depth" / "004.png").write_bytes(b"not an image")
    cv2.imwrite(str(src / "rgb" / "005.png"), frames[0][0])  # no depth partner
    write_calibration(tmp_path / "calib.yaml")
    report = import_folder(src, tmp_path / "out", tmp_path / "calib.yaml", progress=False)
    assert report.written == 4
    assert report.skipped == {"unreadable colour image (.png)": 1, "no depth image with the same name": 1}
    dataset = Dataset(tmp_path / "out")
    loaded = dataset.frame("000")
    np.testing.assert_allclose(loaded.depth, frames[0][1], atol=6e-4)
    assert (loaded.ground_mask == frames[0][2]).mean() > 0.97
    assert loaded.scene_id == "rec" and loaded.extra["floor_fit"] == "ransac"


def test_tum_folder_pairs_by_timestamp(tmp_path):
    src = tmp_path / "tum"
    (src / "rgb").mkdir(parents=True)
    (src / "depth").mkdir()
    rgb_lines, depth_lines = ["# colour"], ["# depth"]
    for i, (rgb, depth, _) in enumerate(recording(3)):
        t = 100.0 + i
        cv2.imwrite(str(src / "rgb" / f"{t:.6f}.png"), rgb)
        cv2.imwrite(str(src / "depth" / f"{t:.6f}.png"), (depth * 5000).astype(np.uint16))
        rgb_lines.append(f"{t:.6f} rgb/{t:.6f}.png")
        offset = 0.005 if i < 2 else 0.3  # the last depth image is too far in time
        depth_lines.append(f"{t + offset:.6f} depth/{t:.6f}.png")
    (src / "rgb.txt").write_text("\n".join(rgb_lines))
    (src / "depth.txt").write_text("\n".join(depth_lines))
    write_calibration(tmp_path / "calib.yaml", depth_scale=5000.0)
    report = import_folder(src, tmp_path / "out", tmp_path / "calib.yaml", progress=False)
    assert report.written == 2 and report.skipped == {"no depth image within 0.02 s": 1}
    frame = Dataset(tmp_path / "out").frame("t100_000000")
    assert frame.depth.max() == pytest.approx(recording(1)[0][1].max(), abs=1e-3)


def test_a_folder_of_the_wrong_shape_is_a_clear_error(tmp_path):
    write_calibration(tmp_path / "calib.yaml")
    with pytest.raises(DatasetError, match="none of the known layouts: TUM"):
        import_folder(tmp_path, tmp_path / "out", tmp_path / "calib.yaml", progress=False)


def write_bag(path, storage, frames, *, imu_pitch=0.05, encoding="rgb8", lag_last=False):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from agninav.ros.messages import camera_info_message, imu_message

    ts = get_typestore(Stores.ROS2_HUMBLE)
    t = ts.types
    header = lambda sec, nsec: t["std_msgs/msg/Header"](  # noqa: E731
        stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id="camera"
    )
    k = CAM.intrinsics
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=8, storage_plugin=plugin) as w:
        conns = {
            name: w.add_connection(topic, kind, typestore=ts)
            for name, topic, kind in (
                ("rgb", "/camera/color/image_raw", "sensor_msgs/msg/Image"),
                ("depth", "/camera/depth/image_raw", "sensor_msgs/msg/Image"),
                ("info", "/camera/color/camera_info", "sensor_msgs/msg/CameraInfo"),
                ("imu", "/imu", "sensor_msgs/msg/Imu"),
            )
        }
        info = camera_info_message(ts, k, 0, "camera")
        w.write(conns["info"], 1, ts.serialize_cdr(info, "sensor_msgs/msg/CameraInfo"))
        for i, (rgb, depth, _) in enumerate(frames):
            sec, nsec = 10 + i, 0
            stamp_ns = sec * 10**9
            q = (0.0, math.sin(imu_pitch / 2), 0.0, math.cos(imu_pitch / 2))
            imu = imu_message(ts, q, stamp_ns, "camera")
            w.write(conns["imu"], stamp_ns, ts.serialize_cdr(imu, "sensor_msgs/msg/Imu"))
            image = t["sensor_msgs/msg/Image"](
                header=header(sec, nsec),
                height=k.height,
                width=k.width,
                encoding=encoding,
                is_bigendian=0,
                step=k.width * 3,
                data=np.ascontiguousarray(rgb).ravel(),
            )
            w.write(conns["rgb"], stamp_ns, ts.serialize_cdr(image, "sensor_msgs/msg/Image"))
            mm = depth_to_millimetres(depth)
            dsec, dnsec = (sec, 500_000_000) if lag_last and i == len(frames) - 1 else (sec, 3_000_000)
            dimage = t["sensor_msgs/msg/Image"](
                header=header(dsec, dnsec),
                height=k.height,
                width=k.width,
                encoding="16UC1",
                is_bigendian=0,
                step=k.width * 2,
                data=mm.view(np.uint8).ravel(),
            )
            w.write(conns["depth"], stamp_ns + 3_000_000, ts.serialize_cdr(dimage, "sensor_msgs/msg/Image"))


BAG_TOPICS = {
    "rgb_topic": "/camera/color/image_raw",
    "depth_topic": "/camera/depth/image_raw",
    "info_topic": "/camera/color/camera_info",
}


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_bag_import_syncs_colour_depth_and_imu(tmp_path, storage):
    frames = recording(4)
    write_bag(tmp_path / "bag", storage, frames, lag_last=True)
    report = import_bag(
        tmp_path / "bag", tmp_path / "out", **BAG_TOPICS, imu_topic="/imu", mount=CameraMount(z_cam=0.6), progress=False
    )
    assert report.written == 3 and report.skipped == {"no depth image within 0.02 s": 1}
    dataset = Dataset(tmp_path / "out")
    frame = dataset.frame("t10_000000")
    np.testing.assert_array_equal(frame.rgb, frames[0][0])
    np.testing.assert_allclose(frame.depth, frames[0][1], atol=6e-4)
    assert frame.camera.mount.pitch == pytest.approx(0.05)
    assert frame.camera.intrinsics == CAM.intrinsics
    assert frame.extra["depth_dt"] == pytest.approx(0.003)


def test_bag_errors_name_the_problem(tmp_path):
    write_bag(tmp_path / "bag", "mcap", recording(2), encoding="yuv422")
    with pytest.raises(DatasetError, match=r"no topic\(s\) \['/nothing'\]; the bag has"):
        import_bag(
            tmp_path / "bag",
            tmp_path / "out",
            **{**BAG_TOPICS, "rgb_topic": "/nothing"},
            mount=CameraMount(z_cam=0.6),
            progress=False,
        )
    reason = r"unsupported colour encoding 'yuv422' \(use one of \['bgr8', 'bgra8', 'mono8', 'rgb8', 'rgba8'\]\)"
    with pytest.raises(DatasetError, match=rf"no frame could be imported \(2 x {reason}\)"):
        import_bag(tmp_path / "bag", tmp_path / "out", **BAG_TOPICS, mount=CameraMount(z_cam=0.6), progress=False)
    assert not (tmp_path / "out").exists()  # nothing usable: no empty data set left behind
    with pytest.raises(DatasetError, match="the depth topic is the colour topic"):
        topics = {**BAG_TOPICS, "depth_topic": BAG_TOPICS["rgb_topic"]}
        import_bag(tmp_path / "bag", tmp_path / "out", **topics, mount=CameraMount(z_cam=0.6), progress=False)
    with pytest.raises(DatasetError, match="cannot read bag"):
        import_bag(tmp_path / "nowhere", tmp_path / "out", **BAG_TOPICS, mount=CameraMount(z_cam=0.6), progress=False)


def test_missing_depth_markers_and_far_readings_are_no_measurement(tmp_path):
    from agninav.data.importers import raw_depth_to_metres

    raw = np.array([[0, 1000, 65535], [20000, 25000, 3000]], np.uint16)
    np.testing.assert_allclose(raw_depth_to_metres(raw, 1000.0), [[0, 1.0, 0], [20.0, 0, 3.0]])
    np.testing.assert_allclose(raw_depth_to_metres(raw, 1000.0, invalid=(), max_depth_m=70.0)[0, 2], 65.535)
    floats = np.array([np.nan, np.inf, -1.0, 2.5], np.float32)
    np.testing.assert_allclose(raw_depth_to_metres(floats, 1.0), [0, 0, 0, 2.5])
    # 7-Scenes style: a frame whose missing depth is 65535 imports as missing, not as 65.5 m.
    src = tmp_path / "rec"
    (src / "rgb").mkdir(parents=True)
    (src / "depth").mkdir()
    rgb, depth, _ = recording(1)[0]
    millimetres = depth_to_millimetres(depth)
    millimetres[:10] = 65535
    cv2.imwrite(str(src / "rgb" / "000.png"), rgb)
    cv2.imwrite(str(src / "depth" / "000.png"), millimetres)
    write_calibration(tmp_path / "calib.yaml")
    import_folder(src, tmp_path / "out", tmp_path / "calib.yaml", progress=False)
    loaded = Dataset(tmp_path / "out").frame("000")
    assert (loaded.depth[:10] == 0).all() and loaded.depth.max() < 20.0


def test_the_floor_fit_prefers_the_floor_to_a_large_bed_top_and_refuses_a_frame_without_floor():
    from agninav.data.floor import fit_floor, floor_mask
    from agninav.data.sample import Box

    cam = small_camera(0.6, width=80, height=60, pitch=np.radians(20))
    # A low bed 0.12 m high under most of the view: its top lies 0.48 m below the camera, inside the height
    # tolerance of the calibration's 0.60 m, and carries more points than the floor beyond it.
    top = Box("bed", "low-lying", (0.0, -3.0, 0.08), (1.5, 3.0, 0.12), (90, 60, 30))
    depth, hit, _ = ray_cast(cam, (top,))
    depth = np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)
    floor = hit == 0
    assert (hit == 1).sum() > 1.2 * floor.sum() > 0  # more bed than floor: the best-supported plane is the bed
    fit = fit_floor(depth, cam)
    mask = floor_mask(depth, cam, fit)
    assert fit.fitted and fit.offset == pytest.approx(0.6, abs=0.02)
    assert (mask & floor).sum() / (mask | floor).sum() >= 0.9  # IoU with the true floor
    # A wall just ahead hides the floor: no fit is reported.
    wall = Box("wall", "ordinary", (0.3, -3.0, 0.0), (0.4, 3.0, 3.0), (200, 200, 200))
    cam = small_camera(0.6, width=80, height=60)
    depth, hit, _ = ray_cast(cam, (wall,))
    assert not (hit == 0).any()
    assert not fit_floor(np.where(np.isfinite(depth), depth, 0.0).astype(np.float32), cam).fitted


def test_a_7_scenes_sequence_imports_with_its_missing_depth_as_missing(tmp_path):
    """The 7-Scenes layout (frame-NNNNNN.color.png / .depth.png / .pose.txt, 65535 = no depth), a fixture in its
    real file names; a folder that also holds plain pairs is refused, naming both layouts."""
    seq = tmp_path / "seq-01"
    seq.mkdir()
    frames = recording(3)
    for i, (rgb, depth, _) in enumerate(frames):
        millimetres = depth_to_millimetres(depth)
        millimetres[0, :] = 65535  # how 7-Scenes marks missing depth
        cv2.imwrite(str(seq / f"frame-{i:06d}.color.png"), rgb)
        cv2.imwrite(str(seq / f"frame-{i:06d}.depth.png"), millimetres)
        np.savetxt(seq / f"frame-{i:06d}.pose.txt", np.eye(4))
    cv2.imwrite(str(seq / "frame-000003.color.png"), frames[0][0])  # its depth is missing
    write_calibration(tmp_path / "calib.yaml")
    report = import_folder(seq, tmp_path / "out", tmp_path / "calib.yaml", progress=False)
    assert report.written == 3 and report.skipped == {"no depth image": 1}
    loaded = Dataset(tmp_path / "out").frame("frame-000001")
    assert (loaded.depth[0] == 0).all()
    np.testing.assert_allclose(loaded.depth[1:], frames[1][1][1:], atol=6e-4)
    (seq / "rgb").mkdir()
    (seq / "depth").mkdir()
    with pytest.raises(DatasetError, match=r"mixes the layouts \['plain pairs.*7-Scenes"):
        import_folder(seq, tmp_path / "out2", tmp_path / "calib.yaml", progress=False)


def _write_nyu_mat(path, frames, scenes, raw=True):
    """A labelled-set file in NYU Depth V2's real layout, as MATLAB v7.3 writes it (HDF5, column-major): images
    (N, 3, W, H) uint8, rawDepths / depths (N, W, H) metres, scenes a 1 x N cell of char arrays."""
    h5py = pytest.importorskip("h5py")
    with h5py.File(path, "w") as f:
        f["images"] = np.stack([rgb.transpose(2, 1, 0) for rgb, _, _ in frames])
        f["rawDepths" if raw else "depths"] = np.stack([depth.T for _, depth, _ in frames]).astype(np.float32)
        refs = f.create_dataset("scenes", (1, len(frames)), dtype=h5py.ref_dtype)
        for i, name in enumerate(scenes):
            refs[0, i] = f.create_dataset(f"#refs#/s{i}", data=np.array([[ord(c)] for c in name], np.uint16)).ref


def test_nyu_labelled_set_imports_colour_raw_depth_and_scenes(tmp_path, capsys):
    from agninav.cli import main

    frames = recording(2)
    _write_nyu_mat(tmp_path / "nyu_depth_v2_labeled.mat", frames, ["kitchen_0028", "office_0003"])
    write_calibration(tmp_path / "calib.yaml")
    argv = ["import", "nyu", str(tmp_path / "nyu_depth_v2_labeled.mat"), "--calibration", str(tmp_path / "calib.yaml")]
    assert main([*argv, "--out", str(tmp_path / "out"), "-q"]) == 0
    assert "imported 2 frames" in capsys.readouterr().out
    dataset = Dataset(tmp_path / "out")
    loaded = dataset.frame("nyu_0001")
    np.testing.assert_array_equal(loaded.rgb, frames[1][0])
    np.testing.assert_allclose(loaded.depth, frames[1][1], atol=6e-4)
    assert loaded.scene_id == "office_0003" and loaded.extra["depth"] == "rawDepths"
    (tmp_path / "bad.mat").write_bytes(b"MATLAB 5.0 MAT-file, not HDF5")
    assert (
        main(
            [
                "import",
                "nyu",
                str(tmp_path / "bad.mat"),
                "--calibration",
                str(tmp_path / "calib.yaml"),
                "--out",
                str(tmp_path / "out2"),
            ]
        )
        == 2
    )
    assert "not a MATLAB v7.3 (HDF5) file" in capsys.readouterr().err and not (tmp_path / "out2").exists()


# ---------------------------------------------------------------------------------------------------------
# Poses, TUM with groundtruth, ScanNet exports, NYU raw scene folders (issue 37)


def wall_ahead(x_cam: float = 0.0, distance: float = 0.3) -> tuple[Box, ...]:
    """A wall ``distance`` in front of a camera at ``x_cam``: a frame that does not see the floor."""
    x = x_cam + distance
    return (Box("wall", "ordinary", (x, -5.0, 0.0), (x + 0.1, 5.0, 4.0), (200, 200, 200)),)


def bed_everywhere(x_cam: float = 0.0) -> tuple[Box, ...]:
    """A 0.12 m high bed top under the whole view of a camera at ``x_cam``: the lowest plane in view is not floor."""
    return (Box("bed", "low-lying", (x_cam - 2.0, -30.0, 0.0), (x_cam + 30.0, 30.0, 0.12), (90, 60, 30)),)


def _yaw(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _r_world_optical(pitch: float, roll: float, yaw: float = 0.0) -> np.ndarray:
    """Rotation of a camera with this project's (pitch, roll), turned by ``yaw`` about a z-up world's vertical."""
    return _yaw(yaw) @ attitude_matrix(pitch, roll) @ OPTICAL_TO_BASE


@pytest.mark.parametrize("pitch_deg, roll_deg", [(0, 0), (20, 0), (35, 0), (35, 5), (0, 5), (-10, -5), (60, -20)])
def test_pose_attitude_round_trips_through_attitude_matrix(pitch_deg, roll_deg):
    pitch, roll = math.radians(pitch_deg), math.radians(roll_deg)
    for yaw in (0.0, 0.7, -2.5):  # the heading does not change pitch or roll
        got = attitude_from_rotation(_r_world_optical(pitch, roll, yaw), up_vector("+z"))
        assert got == pytest.approx((pitch, roll), abs=1e-9)
    # A y-up world (the z-up world turned so that its z axis becomes y) gives the same attitude with up = +y.
    z_to_y = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    r = z_to_y @ _r_world_optical(pitch, roll, 0.3)
    assert attitude_from_rotation(r, up_vector("+y")) == pytest.approx((pitch, roll), abs=1e-9)
    assert attitude_from_rotation(r, up_vector("+z")) != pytest.approx((pitch, roll), abs=1e-3)


def _quaternion(r: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation matrix (the inverse of poses.quaternion_matrix), for writing TUM poses."""
    w = math.sqrt(max(0.0, 1 + np.trace(r))) / 2
    if w > 1e-6:
        return ((r[2, 1] - r[1, 2]) / (4 * w), (r[0, 2] - r[2, 0]) / (4 * w), (r[1, 0] - r[0, 1]) / (4 * w), w)
    raise AssertionError("test rotations stay away from 180 degrees")


TUM_FLOOR_Z, TUM_HEIGHT, TUM_PITCH = 0.3, 1.2, math.radians(20)


def write_tum_with_groundtruth(src, *, nan_frame=None, bad_line=False):
    """A TUM RGB-D folder (rgb.txt, depth.txt, groundtruth.txt, factor 5000) of a camera 1.2 m above a floor that
    lies at z = 0.3 in the motion-capture world, pitched 20 deg; frame 3 faces a wall and sees no floor, frame 4 sees
    only a 0.12 m high bed top (a horizontal plane that is not the floor). Returns the true (pitch, roll) per frame
    id."""
    (src / "rgb").mkdir(parents=True)
    (src / "depth").mkdir()
    rolls = [0.0, math.radians(5), math.radians(-3), 0.0, 0.0]
    rgb_lines, depth_lines, gt_lines = ["# colour images"], ["# depth images"], ["# timestamp tx ty tz qx qy qz qw"]
    truth = {}
    for i, roll in enumerate(rolls):
        t = 1305031102.0 + i
        cam = small_camera(TUM_HEIGHT, pitch=TUM_PITCH, roll=roll, x_cam=0.2 * i)
        boxes = {3: wall_ahead(0.2 * i), 4: bed_everywhere(0.2 * i)}.get(i)
        depth, hit, _ = ray_cast(cam, boxes) if boxes else ray_cast(cam)
        rgb = np.dstack([(hit * 37 % 255).astype(np.uint8)] * 3)
        cv2.imwrite(str(src / "rgb" / f"{t:.6f}.png"), rgb)
        raw = np.rint(np.where(np.isfinite(depth), depth, 0.0) * 5000).astype(np.uint16)
        cv2.imwrite(str(src / "depth" / f"{t:.6f}.png"), raw)
        rgb_lines.append(f"{t:.6f} rgb/{t:.6f}.png")
        depth_lines.append(f"{t + 0.004:.6f} depth/{t:.6f}.png")
        q = _quaternion(attitude_matrix(TUM_PITCH, roll) @ OPTICAL_TO_BASE)
        z = TUM_FLOOR_Z + TUM_HEIGHT
        if i == 0:  # two poses 5 ms either side, 5 cm apart: only interpolation gives the camera's true height
            gt_lines.append(f"{t - 0.005:.4f} {0.2 * i:.4f} 0.0000 {z - 0.05:.4f} " + " ".join(f"{c:.7f}" for c in q))
            gt_lines.append(f"{t + 0.005:.4f} {0.2 * i:.4f} 0.0000 {z + 0.05:.4f} " + " ".join(f"{c:.7f}" for c in q))
        elif i == nan_frame:
            gt_lines.append(f"{t + 0.001:.4f} nan nan nan nan nan nan nan")
        else:
            gt_lines.append(f"{t + 0.001:.4f} {0.2 * i:.4f} 0.0000 {z:.4f} " + " ".join(f"{c:.7f}" for c in q))
        truth[f"t{t:.6f}".replace(".", "_")] = (TUM_PITCH, roll)
    if bad_line:
        gt_lines.insert(2, "1305031102.5 1.0 2.0")
    for name, lines in (("rgb.txt", rgb_lines), ("depth.txt", depth_lines), ("groundtruth.txt", gt_lines)):
        (src / name).write_text("\n".join(lines) + "\n")
    return truth


def test_tum_groundtruth_gives_attitude_and_height_even_without_floor_in_view(tmp_path):
    src = tmp_path / "rgbd_dataset_freiburg1_test"
    truth = write_tum_with_groundtruth(src, nan_frame=2)
    write_calibration(tmp_path / "calib.yaml", depth_scale=5000.0)  # intrinsics; its z_cam 0.6 is not used
    report = import_folder(src, tmp_path / "out", tmp_path / "calib.yaml", progress=False)
    assert report.written == 4
    assert report.skipped == {"non-finite pose in groundtruth.txt (tracking lost)": 1}
    dataset = Dataset(tmp_path / "out")
    assert len(dataset) == 4
    for frame_id in dataset.frame_ids:
        info = dataset.info(frame_id)
        m = info.camera.mount
        assert (m.pitch, m.roll) == pytest.approx(truth[frame_id], abs=1e-3)
        assert m.z_cam == pytest.approx(TUM_HEIGHT, abs=0.01)
        assert info.extra["attitude_source"] == "pose" and info.extra["height_source"] == "pose"
    # Frame 3 faces a wall: no floor fit, yet its height comes from its pose and the floor level of the others.
    blind = dataset.frame("t1305031105_000000")
    assert blind.extra["floor_fit"] == "pose" and not blind.ground_mask.any()
    seen = dataset.frame("t1305031102_000000")
    assert seen.extra["floor_fit"] == "ransac" and abs(seen.extra["floor_disagreement_m"]) < 0.01
    cam = small_camera(TUM_HEIGHT, pitch=TUM_PITCH, x_cam=0.0)
    assert (seen.ground_mask == (ray_cast(cam)[1] == 0)).mean() > 0.97
    # Frame 4's only plane is the bed top, 0.12 m off the floor level of the others: rejected as an outlier, its mask
    # comes from the pose plane (no floor pixel in view) and the fit's disagreement is recorded.
    bed = dataset.frame("t1305031106_000000")
    assert bed.extra["floor_fit"] == "pose" and bed.extra["floor_disagreement_m"] == pytest.approx(-0.12, abs=0.01)
    assert not bed.ground_mask.any() and report.fits_rejected == 1
    assert report.floor_from_pose == 2 and "floor_fit: pose" in report.summary()


def test_tum_groundtruth_errors_name_file_and_line_and_the_missing_intrinsics(tmp_path):
    src = tmp_path / "tum"
    write_tum_with_groundtruth(src, bad_line=True)
    write_calibration(tmp_path / "calib.yaml", depth_scale=5000.0)
    with pytest.raises(DatasetError, match=r"groundtruth.txt:3: expected 'timestamp tx ty tz qx qy qz qw'"):
        import_folder(src, tmp_path / "out", tmp_path / "calib.yaml", progress=False)
    with pytest.raises(DatasetError, match=r"intrinsics: give --camera fr1\|fr2\|fr3 or --calibration"):
        import_folder(src, tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()
    (src / "groundtruth.txt").write_text(
        "\n".join(line for i, line in enumerate((src / "groundtruth.txt").read_text().splitlines()) if i != 2)
    )
    # --camera fr3 gives TUM's 640 x 480 fr3 intrinsics (this fixture is 80 x 60, so every frame says so).
    with pytest.raises(DatasetError, match=r"colour image 80x60 does not match the calibration 640x480"):
        import_folder(src, tmp_path / "out", camera="fr3", progress=False)
    # Without groundtruth.txt a TUM folder has no height source: the calibration is required, and says so.
    (src / "groundtruth.txt").unlink()
    with pytest.raises(DatasetError, match=r"no camera height source \(no groundtruth.txt\): give --calibration"):
        import_folder(src, tmp_path / "out", camera="fr1", progress=False)


def test_quaternions_of_tum_poses_are_normalised_rotations():
    r = quaternion_matrix(0.1, -0.2, 0.3, 0.9)  # not unit length, as rounded files are
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)


SCANNET_HEIGHT, SCANNET_PITCH, SCANNET_FLOOR_Z = 0.8, 0.3, -0.2


def write_scannet(src, n=4, *, lost=2, wrong_size=None, walls=False):
    """A ScanNet SensReader export: color/N.jpg at twice the depth resolution (160 x 120), depth/N.png (80 x 60
    millimetres), pose/N.txt (4 x 4 camera-to-world, ``-inf`` where tracking was lost), intrinsic/*.txt (4 x 4)."""
    for sub in ("color", "depth", "pose", "intrinsic"):
        (src / sub).mkdir(parents=True, exist_ok=True)
    k = CAM.intrinsics
    # Twice the resolution, its principal point 3 and 2 depth pixels off the depth camera's (u' = 2 u + 0.5 + 6):
    # only a resampling that follows both K lands the colours on the right depth pixels, a plain resize does not.
    k_colour = dataclasses.replace(
        k, width=2 * k.width, height=2 * k.height, fx=2 * k.fx, fy=2 * k.fy, cx=2 * k.cx + 6.5, cy=2 * k.cy - 3.5
    )
    for name, kk in (("intrinsic_color.txt", k_colour), ("intrinsic_depth.txt", k)):
        m = np.eye(4)
        m[:3, :3] = kk.matrix
        np.savetxt(src / "intrinsic" / name, m, fmt="%f")
    colours = []
    for i in range(n):
        mount = CameraMount(z_cam=SCANNET_HEIGHT, pitch=SCANNET_PITCH, x_cam=0.15 * i)
        scene = wall_ahead(0.15 * i) if walls else SAMPLE_SCENE
        depth, hit, _ = ray_cast(CalibratedCamera(k, mount), scene)
        _, hit_colour, _ = ray_cast(CalibratedCamera(k_colour, mount), scene)
        colour = np.dstack([(hit_colour * 37 % 255).astype(np.uint8)] * 3)
        cv2.imwrite(str(src / "color" / f"{i}.jpg"), colour, [cv2.IMWRITE_JPEG_QUALITY, 100])
        mm = depth_to_millimetres(np.where(np.isfinite(depth), depth, 0.0))
        if i == wrong_size:
            mm = mm[::2, ::2]
        cv2.imwrite(str(src / "depth" / f"{i}.png"), mm)
        pose = np.eye(4)
        pose[:3, :3] = _r_world_optical(SCANNET_PITCH, 0.0, yaw=0.4)
        pose[:3, 3] = (1.0 + 0.15 * i, 2.0, SCANNET_FLOOR_Z + SCANNET_HEIGHT)
        if i == lost:
            pose[:] = -np.inf
        np.savetxt(src / "pose" / f"{i}.txt", pose, fmt="%f")
        colours.append(np.dstack([(hit * 37 % 255).astype(np.uint8)] * 3))
    return colours


def test_scannet_export_resamples_colour_into_the_depth_grid_and_skips_lost_poses(tmp_path):
    src = tmp_path / "scene0000_00"
    colours = write_scannet(src)
    report = import_folder(src, tmp_path / "out", progress=False)  # no calibration: the folder has intrinsics
    assert report.written == 3 and report.skipped == {"non-finite pose in pose/N.txt (tracking lost)": 1}
    dataset = Dataset(tmp_path / "out")
    frame = dataset.frame("1")
    # The depth camera's grid, from intrinsic_depth.txt (written with %f, as SensReader does).
    assert dataclasses.astuple(frame.camera.intrinsics) == pytest.approx(dataclasses.astuple(CAM.intrinsics), abs=1e-6)
    assert frame.rgb.shape == (60, 80, 3)
    close = np.abs(frame.rgb.astype(int) - colours[1].astype(int)).max(axis=2) <= 12
    assert close.mean() > 0.85  # the 160 x 120 colour lands on the right depth pixels (edges and JPEG aside)
    resized = cv2.resize(cv2.imread(str(src / "color" / "1.jpg")), (80, 60), interpolation=cv2.INTER_AREA)
    assert (np.abs(resized.astype(int) - colours[1].astype(int)).max(axis=2) <= 12).mean() < 0.8
    m = frame.camera.mount
    assert m.z_cam == pytest.approx(SCANNET_HEIGHT, abs=0.01) and m.pitch == pytest.approx(SCANNET_PITCH, abs=1e-4)
    assert m.roll == pytest.approx(0.0, abs=1e-4)
    assert frame.extra["floor_fit"] == "ransac"


def test_scannet_wrong_depth_size_missing_intrinsics_and_mixed_layouts_are_one_clear_line(tmp_path):
    src = tmp_path / "scene"
    write_scannet(src, n=2, lost=None, wrong_size=1)
    report = import_folder(src, tmp_path / "out", progress=False)
    assert report.skipped == {"depth image 40x30 does not match the recording's 80x60": 1}
    (src / "intrinsic" / "intrinsic_color.txt").unlink()
    with pytest.raises(DatasetError, match=r"intrinsic_color.txt: missing"):
        import_folder(src, tmp_path / "out2", progress=False)
    cv2.imwrite(str(src / "frame-000000.color.png"), np.zeros((60, 80, 3), np.uint8))
    with pytest.raises(DatasetError, match=r"mixes the layouts \['7-Scenes.*ScanNet export"):
        import_folder(src, tmp_path / "out3", progress=False)


NYU_HEIGHT, NYU_PITCH, NYU_ROLL = 1.3, math.radians(25), math.radians(4)


def _shifted(boxes: tuple[Box, ...], dx: float, dy: float) -> tuple[Box, ...]:
    """The scene moved horizontally by (dx, dy): a camera at the origin sees it as if it stood at (-dx, -dy)."""
    return tuple(
        dataclasses.replace(b, lo=(b.lo[0] + dx, b.lo[1] + dy, b.lo[2]), hi=(b.hi[0] + dx, b.hi[1] + dy, b.hi[2]))
        for b in boxes
    )


def write_nyu_raw(src):
    """An NYU Depth V2 raw scene folder: r-<t>-<n>.ppm colour, d-<t>-<n>.pgm raw disparity (P5, 16-bit, stored least
    significant byte first as NYU's files are), a-<t>-<n>.dump accelerometer (4 float64), INDEX.txt. The depth
    camera stands where the toolbox's extrinsics put it, 2.5 cm to the colour camera's left (its 0.43 deg rotation
    is left out). Frame 1 faces a wall. Returns the colour camera's true depth per frame id."""
    from agninav.data.importers import NYU_COLOUR, NYU_DEPTH, NYU_DEPTH_PARAMS, NYU_DEPTH_TO_COLOUR_TRANSLATION
    from agninav.data.sample import SAMPLE_SCENE

    src.mkdir(parents=True)
    mount = CameraMount(z_cam=NYU_HEIGHT, pitch=NYU_PITCH, roll=NYU_ROLL)
    r_base_optical = attitude_matrix(NYU_PITCH, NYU_ROLL) @ OPTICAL_TO_BASE
    offset = r_base_optical @ NYU_DEPTH_TO_COLOUR_TRANSLATION  # the depth camera, seen from the colour camera
    up_optical = r_base_optical.T @ np.array([0.0, 0.0, 1.0])
    names, truth = [], {}
    for i, scene in enumerate((SAMPLE_SCENE, wall_ahead(distance=0.8))):  # the Kinect sees from 0.5 m on
        t = 1315329536.5 + i
        depth, _, _ = ray_cast(CalibratedCamera(NYU_DEPTH, mount), _shifted(scene, -offset[0], -offset[1]))
        colour_depth, hit, _ = ray_cast(CalibratedCamera(NYU_COLOUR, mount), scene)
        a, b = NYU_DEPTH_PARAMS
        valid = np.isfinite(depth) & (depth > 0.5) & (depth < 9.0)  # else the sensor's 2047: no reading
        raw = np.where(valid, np.rint(b - a / np.where(valid, depth, 1.0)), 2047).astype("<u2")
        r, d, acc = f"r-{t:.6f}-{100 + i}.ppm", f"d-{t + 0.01:.6f}-{200 + i}.pgm", f"a-{t + 0.1:.6f}-{300 + i}.dump"
        cv2.imwrite(str(src / r), np.dstack([(hit * 37 % 255).astype(np.uint8)] * 3))
        (src / d).write_bytes(b"P5\n640 480\n65535\n" + raw.tobytes())
        (src / acc).write_bytes(np.array([*(9.81 * up_optical), -12.0], "<f8").tobytes())
        names += [r, d, acc]
        seen = np.isfinite(colour_depth) & (colour_depth > 0.5) & (colour_depth < 9.0)
        truth[r.removesuffix(".ppm")] = np.where(seen, colour_depth, 0.0)
    (src / "INDEX.txt").write_text("\n".join(sorted(names)) + "\n")
    return truth


def test_nyu_raw_scene_depth_from_disparity_attitude_from_accelerometer_height_from_floor(tmp_path, monkeypatch):
    from agninav.data import importers

    r = importers.NYU_DEPTH_TO_COLOUR_ROTATION  # the toolbox's: a proper rotation, 0.43 deg from identity
    assert np.linalg.det(r) == pytest.approx(1.0) and np.degrees(np.arccos((np.trace(r) - 1) / 2)) < 0.5
    # ray_cast's mount cannot tilt the depth camera by that rotation: the fixture renders only the 2.5 cm offset.
    monkeypatch.setattr(importers, "NYU_DEPTH_TO_COLOUR_ROTATION", np.eye(3))
    src = tmp_path / "bedroom_0001"
    truth = write_nyu_raw(src)
    report = import_folder(src, tmp_path / "out", progress=False)
    assert report.written == 2 and report.floor_unknown == 1
    assert "1 of them have no trustworthy floor or height (floor_fit: none)" in report.summary()
    dataset = Dataset(tmp_path / "out")
    seen_id, blind_id = sorted(truth)
    frame = dataset.frame(seen_id)
    both = (frame.depth > 0) & (truth[seen_id] > 0)
    assert both.mean() > 0.6
    error = np.abs(frame.depth[both] - truth[seen_id][both])
    # Disparity steps: 351.3 / (1092.5 - raw) moves by d^2 / 351.3 per raw unit (2.6 cm at 3 m, half of it rounded).
    # Without the 2.5 cm depth-to-colour offset (or with it the wrong way) 94 % of the pixels meet this, not 99.7 %.
    assert np.median(error) < 0.01 and np.mean(error < 0.5 * truth[seen_id][both] ** 2 / 351.3 + 0.02) > 0.98
    m = frame.camera.mount
    assert (m.pitch, m.roll) == pytest.approx((NYU_PITCH, NYU_ROLL), abs=1e-6)
    assert m.z_cam == pytest.approx(NYU_HEIGHT, abs=0.02)
    assert frame.extra["floor_fit"] == "ransac" and frame.extra["height_source"] == "floor"
    assert frame.extra["attitude_source"] == "imu"
    # The frame facing a wall: no floor, no height; its mask marks no floor and its labels are all unknown.
    blind = dataset.frame(blind_id)
    assert blind.extra["floor_fit"] == "none" and blind.extra["height_source"] == "none"
    assert not blind.ground_mask.any()
    labels = column_min(depth_for_labels(blind), blind.ground_mask, blind.camera, 0.5)
    assert (labels.state == UNKNOWN).all()
    assert (column_min(blind.depth, blind.ground_mask, blind.camera, 0.5).state != UNKNOWN).any()  # not by chance
    from agninav.labeling import LabelJob, label_frame

    assert (label_frame(blind, LabelJob(h_max=0.5))[0].state == UNKNOWN).all()  # what `agninav labels` writes


def test_import_folder_command_writes_dataset_job_record_and_previews(tmp_path, capsys):
    from agninav.cli import main

    src = tmp_path / "scene0001_00"
    write_scannet(src, n=3, lost=None)
    argv = ["import", "folder", str(src), "--out", str(tmp_path / "out"), "--preview-every", "2", "-q"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "imported 3 frames" in out and "2 previews in previews/" in out
    assert sorted(p.name for p in (tmp_path / "out" / "previews").iterdir()) == ["0.png", "2.png"]
    assert cv2.imread(str(tmp_path / "out" / "previews" / "0.png")) is not None
    assert (tmp_path / "out" / "job.yaml").is_file() and len(Dataset(tmp_path / "out")) == 3
    # A layout without intrinsics or height: the calibration is required, one line, exit 2, nothing written.
    pairs = tmp_path / "pairs"
    (pairs / "rgb").mkdir(parents=True)
    (pairs / "depth").mkdir()
    assert main(["import", "folder", str(pairs), "--out", str(tmp_path / "out2")]) == 2
    err = capsys.readouterr().err
    assert "no intrinsics and no camera height: give --calibration" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out2").exists()


def test_a_recording_in_which_no_frame_shows_the_floor_says_so_and_claims_no_floor(tmp_path):
    src = tmp_path / "scene"
    write_scannet(src, n=2, lost=None, walls=True)
    report = import_folder(src, tmp_path / "out", progress=False)
    assert report.written == 2 and report.floor_unknown == 2
    assert (
        "no frame shows a floor perpendicular to the up axis +z" in report.summary() and "--up-axis" in report.summary()
    )
    for frame in Dataset(tmp_path / "out"):
        assert frame.extra["height_source"] == "none" and frame.extra["floor_fit"] == "none"
        assert not frame.ground_mask.any()


def test_a_wrong_up_axis_is_named_in_the_error(tmp_path):
    src = tmp_path / "scene"
    write_scannet(src, n=2, lost=None)
    # With -z as up every camera hangs upside down (roll near 180 deg): no frame can be used, and the line says why.
    with pytest.raises(DatasetError, match=r"no frame could be imported \(2 x attitude beyond .*wrong up axis\?\)"):
        import_folder(src, tmp_path / "out", up_axis="-z", progress=False)
    assert not (tmp_path / "out").exists()


def test_floor_fit_without_a_known_height_finds_the_lowest_large_plane_and_the_height():
    cam = small_camera(0.6, width=80, height=60, pitch=np.radians(20))
    top = Box("bed", "low-lying", (0.0, -3.0, 0.08), (1.5, 3.0, 0.12), (90, 60, 30))
    depth, _, _ = ray_cast(cam, (top,))
    depth = np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)
    wrong = small_camera(1.7, width=80, height=60, pitch=np.radians(20))  # its z_cam must not matter
    fit = fit_floor(depth, wrong, known_height=False)
    assert fit.fitted and fit.offset == pytest.approx(0.6, abs=0.01)
    assert not fit_floor(depth, wrong).fitted  # with the height constraint the wrong z_cam finds nothing


def test_evaluate_perception_runs_on_each_imported_format(tmp_path, monkeypatch, capsys):
    from agninav.cli import main
    from agninav.data import importers
    from agninav.perception.checkpoint import save_model
    from agninav.perception.model import I2S
    from test_perception import tiny_config

    monkeypatch.setattr(importers, "NYU_DEPTH_TO_COLOUR_ROTATION", np.eye(3))  # as the NYU raw test renders
    write_calibration(tmp_path / "calib.yaml", depth_scale=5000.0)
    write_tum_with_groundtruth(tmp_path / "tum")
    write_scannet(tmp_path / "scannet")
    write_nyu_raw(tmp_path / "nyu")
    save_model(I2S(tiny_config()).eval(), tmp_path / "model")  # untrained: the pipeline, not the accuracy
    for name, extra in (("tum", ["--calibration", str(tmp_path / "calib.yaml")]), ("scannet", []), ("nyu", [])):
        data = tmp_path / f"data-{name}"
        assert main(["import", "folder", str(tmp_path / name), "--out", str(data), "--preview-every", "0", *extra]) == 0
        assert "imported" in capsys.readouterr().out
        argv = ["evaluate", "perception", "--model", str(tmp_path / "model"), "--data", str(data), "--split", "train"]
        assert main([*argv, "--h-max", "0.5", "--out", str(tmp_path / f"ev-{name}"), "-q"]) == 0
        table = capsys.readouterr().out
        assert (tmp_path / f"ev-{name}" / "perception.md").read_text() in table
        row = next(line for line in table.splitlines() if "| 0.50 |" in line)
        assert math.isfinite(float(row.split("|")[3]))  # a scan MAE over the imported frames' labels
