"""Importing real recordings: image folders and rosbag2 bags the tests write themselves."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
import yaml

from agninav.config import CameraMount, to_dict
from agninav.data.floor import fit_floor, floor_mask
from agninav.data.format import Dataset, depth_to_millimetres
from agninav.data.importers import import_bag, import_folder
from agninav.data.sample import ray_cast
from agninav.errors import DatasetError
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
    with pytest.raises(DatasetError, match="neither a TUM-style folder"):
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
