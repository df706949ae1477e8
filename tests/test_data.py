"""Dataset format and label file: round trips, clear errors, and no half-written files."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from agninav.data.format import Dataset, DatasetWriter, Frame, check_scene_splits, depth_to_millimetres
from agninav.data.labelfile import load_labels, save_labels
from agninav.errors import DatasetError
from agninav.labels import column_min


@pytest.fixture
def dataset(tmp_path, sample_frames):
    writer = DatasetWriter(tmp_path / "ds", name="test")
    for i, name in enumerate(("dmr1", "dmr5")):
        frame = dataclasses.replace(
            sample_frames[name], frame_id=f"f{i}", split="train" if i == 0 else "val", scene_id=f"scene{i}"
        )
        writer.write(frame)
    return Dataset(tmp_path / "ds")


def test_round_trip_keeps_images_millimetre_depth_mask_and_calibration(dataset, sample_frames):
    original = sample_frames["dmr5"]
    loaded = dataset.frame("f1")
    np.testing.assert_array_equal(loaded.rgb, original.rgb)
    np.testing.assert_array_equal(loaded.ground_mask, original.ground_mask)
    np.testing.assert_allclose(loaded.depth, original.depth, atol=0.0005 + 1e-7)
    assert loaded.camera == original.camera
    assert loaded.split == "val" and loaded.scene_id == "scene1" and loaded.source == "agninav.data.sample"
    assert dataset.frame_ids == ["f0", "f1"] and len(dataset) == 2
    assert dataset.splits() == {"train": ["f0"], "val": ["f1"], "test": []}
    check_scene_splits(dataset)


def test_a_scene_in_two_splits_is_rejected(dataset, sample_frames):
    frame = dataclasses.replace(sample_frames["dmr1"], frame_id="f2", scene_id="scene0", split="test")
    DatasetWriter(dataset.root).write(frame)
    with pytest.raises(DatasetError, match="scene 'scene0' is in splits 'train' and 'test'"):
        check_scene_splits(Dataset(dataset.root))


def test_depth_encoding_is_ros_16uc1():
    mm = depth_to_millimetres(np.array([[0.0, np.nan, np.inf, -1.0, 1.2345, 70.0]], np.float32))
    np.testing.assert_array_equal(mm, [[0, 0, 0, 0, 1234, 65535]])  # 1.2345 f32 is 1.23449...
    assert mm.dtype == np.uint16


def test_bad_frames_and_files_name_the_problem(dataset, tmp_path, sample_frames):
    frame = sample_frames["dmr1"]
    with pytest.raises(DatasetError, match="depth is float32\\[480, 639\\]"):
        Frame("x", frame.rgb, frame.depth[:, :639], frame.ground_mask, frame.camera)
    with pytest.raises(DatasetError, match="frame_id"):
        Frame("../x", frame.rgb, frame.depth, frame.ground_mask, frame.camera)
    with pytest.raises(DatasetError, match="split"):
        Frame("x", frame.rgb, frame.depth, frame.ground_mask, frame.camera, split="training")
    with pytest.raises(DatasetError, match="no such dataset"):
        Dataset(tmp_path / "nowhere")
    (dataset.root / "depth" / "f0.png").unlink()
    with pytest.raises(DatasetError, match="f0.png: missing"):
        dataset.frame("f0")
    meta = json.loads((dataset.root / "frames" / "f1.json").read_text())
    meta["camera"]["intrinsics"]["fy"] = -1
    (dataset.root / "frames" / "f1.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match=r"f1\.json: camera\.intrinsics\.fy = -1"):
        dataset.frame("f1")
    (dataset.root / "dataset.yaml").write_text("format: something-else\n")
    with pytest.raises(DatasetError, match="not an agninav-rgbd dataset"):
        Dataset(dataset.root)


def test_a_frame_exists_only_once_its_json_is_written(tmp_path, sample_frames, monkeypatch):
    writer = DatasetWriter(tmp_path / "ds")
    frame = sample_frames["dmr1"]
    import agninav.data.format as fmt

    def failing_mask(path, image):
        if "mask" in str(path):
            raise KeyboardInterrupt  # the writer is interrupted before the mask and the JSON
        real(path, image)

    real = fmt._write_png
    monkeypatch.setattr(fmt, "_write_png", failing_mask)
    with pytest.raises(KeyboardInterrupt):
        writer.write(frame)
    assert not writer.has_frame("dmr1") and len(Dataset(tmp_path / "ds")) == 0
    assert not list((tmp_path / "ds").rglob("*.tmp"))
    monkeypatch.setattr(fmt, "_write_png", real)
    writer.write(frame)  # resume
    assert writer.has_frame("dmr1") and len(Dataset(tmp_path / "ds")) == 1


def test_label_file_round_trip_and_atomic_write(dataset, tmp_path, monkeypatch):
    frames = list(dataset)
    labels = [column_min(f.depth, f.ground_mask, f.camera, 0.5) for f in frames]
    path = tmp_path / "labels.npz"
    save_labels(path, [f.frame_id for f in frames], labels, {"strategy": "colmin"})
    loaded = load_labels(path)
    assert loaded.meta["strategy"] == "colmin" and len(loaded) == 2
    for f, lab in zip(frames, labels, strict=True):
        back = loaded.labels(f.frame_id)
        for name in ("z", "x", "range", "blind_depth", "state"):
            np.testing.assert_array_equal(getattr(back, name), getattr(lab, name))
        assert back.h_max == 0.5
    with pytest.raises(DatasetError, match="'nope' is not in this label file"):
        loaded.labels("nope")

    def crash(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez_compressed", crash)
    with pytest.raises(OSError, match="disk full"):
        save_labels(path, [f.frame_id for f in frames], labels, {"strategy": "other"})
    assert load_labels(path).meta["strategy"] == "colmin"  # the old file is intact
    assert not list(tmp_path.glob(".labels.npz.*"))
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(DatasetError, match="junk.npz"):
        load_labels(tmp_path / "junk.npz")
