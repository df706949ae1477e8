"""The on-disk dataset format for calibrated RGB-D frames (``docs/dataset.md``): reader and writer.

Layout of a dataset folder::

    dataset.yaml        format name and version, dataset name and description
    rgb/<id>.png        8-bit RGB image
    depth/<id>.png      16-bit depth in millimetres (ROS 16UC1), 0 = no measurement
    mask/<id>.png       8-bit traversability mask, 255 = traversable ground, 0 = anything else
    segment/<id>.png    optional 16-bit segmentation: 0 nothing, 1 floor, 2 + i primitive i of the scene
    scenes/<scene>.json optional scene description (synthetic data: primitives with hazard classes)
    frames/<id>.json    calibration (intrinsics, mount) and provenance; written last, so a frame exists
                        exactly when its JSON does and an interrupted writer leaves no half frame.

Every file is written to a temporary name and renamed.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from agninav.atomic import atomic_write_bytes
from agninav.config import CalibratedCamera, from_dict, to_dict
from agninav.errors import ConfigError, DatasetError

FORMAT_NAME = "agninav-rgbd"
FORMAT_VERSION = 1
SPLITS = ("train", "val", "test")
DEPTH_MAX_MM = 65535
"""Largest storable depth (65.535 m); farther readings are clipped to it."""
_FRAME_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


@dataclass
class Frame:
    """One calibrated RGB-D frame in memory.

    Attributes:
        frame_id: unique name inside the dataset (letters, digits, ``_ . -``).
        rgb: (H, W, 3) uint8 RGB image.
        depth: (H, W) float32 z-depth in metres of the colour camera's optical frame; 0 = no measurement.
        ground_mask: (H, W) bool, True = traversable ground.
        camera: intrinsics and mounting, with this frame's actual pitch and roll.
        scene_id: the scene the frame shows; splits never share a scene.
        split: ``train``, ``val`` or ``test``.
        source: provenance, e.g. ``sample``, ``mujoco``, or the sensor of a real recording.
        extra: further JSON-serialisable metadata (e.g. robot pose, hazard annotations).
        segment: optional (H, W) uint16 segmentation: 0 nothing, 1 floor, 2 + i primitive i of the scene.
    """

    frame_id: str
    rgb: np.ndarray
    depth: np.ndarray
    ground_mask: np.ndarray
    camera: CalibratedCamera
    scene_id: str = ""
    split: str = "train"
    source: str = ""
    extra: dict[str, Any] = field(default_factory=dict)
    segment: np.ndarray | None = None

    def __post_init__(self) -> None:
        if not _FRAME_ID.match(self.frame_id):
            raise DatasetError(f"frame_id = {self.frame_id!r}: use letters, digits, '_', '.', '-'")
        if self.split not in SPLITS:
            raise DatasetError(f"frame {self.frame_id}: split = {self.split!r}: must be one of {SPLITS}")
        k = self.camera.intrinsics
        expected = (k.height, k.width)
        for name, array, dtype, shape in (
            ("rgb", self.rgb, np.uint8, (*expected, 3)),
            ("depth", self.depth, np.float32, expected),
            ("ground_mask", self.ground_mask, np.bool_, expected),
            *((("segment", self.segment, np.uint16, expected),) if self.segment is not None else ()),
        ):
            if array.shape != shape or array.dtype != dtype:
                raise DatasetError(
                    f"frame {self.frame_id}: {name} is {array.dtype}{list(array.shape)}, expected "
                    f"{np.dtype(dtype)}{list(shape)} for the {k.width}x{k.height} camera"
                )


FLOOR_UNKNOWN = "none"
"""``extra["floor_fit"]`` of an imported frame with no trustworthy floor and no height to derive it from."""


def depth_for_labels(frame: Frame) -> np.ndarray:
    """The depth that height-conditioned labels (column-minimum, label stores) may use for ``frame``.

    A frame whose floor and camera height are unknown (``extra["floor_fit"] == "none"``, from the importers)
    cannot say which points lie in the protected band, nor which are floor: it offers no depth evidence, so
    every column of its labels is unknown (the label rule's own meaning of "no measurement"), never free and
    never an obstacle at a guessed height. Every other frame gives its own depth.

    Returns:
        (H, W) float32 metres: ``frame.depth``, or zeros for a frame with an unknown floor.
    """
    if frame.extra.get("floor_fit") == FLOOR_UNKNOWN:
        return np.zeros_like(frame.depth)
    return frame.depth


def depth_to_millimetres(depth_m: np.ndarray) -> np.ndarray:
    """float metres -> uint16 millimetres (ROS 16UC1): missing values -> 0, far values clipped."""
    with np.errstate(invalid="ignore"):
        mm = np.rint(np.where(np.isfinite(depth_m) & (depth_m > 0), depth_m, 0.0) * 1000.0)
    return np.clip(mm, 0, DEPTH_MAX_MM).astype(np.uint16)


def _write_png(path: Path, image: np.ndarray) -> None:
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise DatasetError(f"{path}: PNG encoding failed for {image.dtype}{list(image.shape)}")
    atomic_write_bytes(path, buf.tobytes())


def _read_png(path: Path, flags: int) -> np.ndarray:
    if not path.is_file():
        raise DatasetError(f"{path}: missing")
    image = cv2.imread(str(path), flags)
    if image is None:
        raise DatasetError(f"{path}: not a readable PNG")
    return image


class DatasetWriter:
    """Writes frames into a dataset folder (creating it), one complete frame at a time.

    Frames already present are kept, so a generator can resume: check :meth:`has_frame` first.
    """

    def __init__(self, root: str | os.PathLike, *, name: str = "", description: str = "") -> None:
        self.root = Path(root)
        for sub in ("rgb", "depth", "mask", "segment", "scenes", "frames"):
            (self.root / sub).mkdir(parents=True, exist_ok=True)
        header = self.root / "dataset.yaml"
        if header.exists():
            _read_header(header)
        else:
            text = yaml.safe_dump(
                {"format": FORMAT_NAME, "version": FORMAT_VERSION, "name": name, "description": description},
                sort_keys=False,
            )
            atomic_write_bytes(header, text.encode())

    def has_frame(self, frame_id: str) -> bool:
        """True when the frame was written completely."""
        return (self.root / "frames" / f"{frame_id}.json").is_file()

    def has_scene(self, scene_id: str) -> bool:
        """True when the scene description is present."""
        return (self.root / "scenes" / f"{scene_id}.json").is_file()

    def write_scene(self, scene_id: str, description_json: str) -> None:
        """Store a scene description (``scenes/<scene_id>.json``) beside the frames that show it."""
        atomic_write_bytes(self.root / "scenes" / f"{scene_id}.json", description_json.encode())

    def write(self, frame: Frame) -> None:
        """Write the frame's images, then its calibration JSON (which marks it complete)."""
        fid = frame.frame_id
        _write_png(self.root / "rgb" / f"{fid}.png", cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR))
        _write_png(self.root / "depth" / f"{fid}.png", depth_to_millimetres(frame.depth))
        _write_png(self.root / "mask" / f"{fid}.png", frame.ground_mask.astype(np.uint8) * 255)
        if frame.segment is not None:
            _write_png(self.root / "segment" / f"{fid}.png", frame.segment)
        meta = {
            "frame_id": fid,
            "camera": to_dict(frame.camera),
            "scene_id": frame.scene_id,
            "split": frame.split,
            "source": frame.source,
            "extra": frame.extra,
        }
        atomic_write_bytes(self.root / "frames" / f"{fid}.json", json.dumps(meta, indent=1).encode())


def _read_header(path: Path) -> dict:
    try:
        header = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise DatasetError(f"{path}: cannot read dataset header ({exc})") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT_NAME:
        raise DatasetError(f"{path}: format = {header!r}: not an {FORMAT_NAME} dataset")
    if header.get("version") != FORMAT_VERSION:
        raise DatasetError(f"{path}: version = {header.get('version')!r}: this AgniNav reads version {FORMAT_VERSION}")
    return header


@dataclass(frozen=True)
class FrameInfo:
    """A frame's calibration and provenance, read without its images."""

    frame_id: str
    camera: CalibratedCamera
    scene_id: str
    split: str
    source: str
    extra: dict[str, Any]


class Dataset:
    """Read access to a dataset folder; frames in sorted frame-id order.

    Raises:
        DatasetError: when the folder is not a dataset of this format and version.
    """

    def __init__(self, root: str | os.PathLike) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise DatasetError(f"{self.root}: no such dataset folder")
        self.header = _read_header(self.root / "dataset.yaml")
        self.frame_ids = sorted(p.stem for p in (self.root / "frames").glob("*.json"))

    def __len__(self) -> int:
        return len(self.frame_ids)

    def __iter__(self) -> Iterator[Frame]:
        for fid in self.frame_ids:
            yield self.frame(fid)

    def info(self, frame_id: str) -> FrameInfo:
        """Calibration and provenance of one frame (reads only its JSON)."""
        path = self.root / "frames" / f"{frame_id}.json"
        try:
            meta = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise DatasetError(f"{path}: cannot read frame metadata ({exc})") from None
        try:
            camera = from_dict(CalibratedCamera, meta.get("camera"), "camera")
        except ConfigError as exc:
            raise DatasetError(f"{path}: {exc}") from None
        split = meta.get("split", "train")
        if split not in SPLITS:
            raise DatasetError(f"{path}: split = {split!r}: must be one of {SPLITS}")
        return FrameInfo(
            frame_id,
            camera,
            str(meta.get("scene_id", "")),
            split,
            str(meta.get("source", "")),
            dict(meta.get("extra", {})),
        )

    def frame(self, frame_id: str) -> Frame:
        """Load one frame: images, depth in metres and mask.

        Raises:
            DatasetError: a missing or unreadable file, or images whose size or type does not fit the
                frame's calibration.
        """
        info = self.info(frame_id)
        rgb = _read_png(self.root / "rgb" / f"{frame_id}.png", cv2.IMREAD_COLOR)
        depth_path = self.root / "depth" / f"{frame_id}.png"
        depth = _read_png(depth_path, cv2.IMREAD_UNCHANGED)
        if depth.dtype != np.uint16 or depth.ndim != 2:
            raise DatasetError(f"{depth_path}: depth must be 16-bit single-channel millimetres, got {depth.dtype}")
        mask = _read_png(self.root / "mask" / f"{frame_id}.png", cv2.IMREAD_GRAYSCALE)
        segment_path = self.root / "segment" / f"{frame_id}.png"
        segment = _read_png(segment_path, cv2.IMREAD_UNCHANGED) if segment_path.is_file() else None
        try:
            return Frame(
                frame_id=frame_id,
                rgb=cv2.cvtColor(rgb, cv2.COLOR_BGR2RGB),
                depth=(depth.astype(np.float64) / 1000.0).astype(np.float32),
                ground_mask=mask > 127,
                camera=info.camera,
                scene_id=info.scene_id,
                split=info.split,
                source=info.source,
                extra=info.extra,
                segment=segment,
            )
        except DatasetError as exc:
            raise DatasetError(f"{self.root}: {exc}") from None

    def scene_description(self, scene_id: str) -> str | None:
        """The JSON text of ``scenes/<scene_id>.json``, or None when the dataset has none."""
        path = self.root / "scenes" / f"{scene_id}.json"
        return path.read_text() if path.is_file() else None

    def splits(self) -> dict[str, list[str]]:
        """Frame ids per split."""
        out: dict[str, list[str]] = {s: [] for s in SPLITS}
        for fid in self.frame_ids:
            out[self.info(fid).split].append(fid)
        return out


def check_scene_splits(dataset: Dataset) -> None:
    """Raise DatasetError if any scene appears in more than one split."""
    seen: dict[str, str] = {}
    for fid in dataset.frame_ids:
        info = dataset.info(fid)
        if info.scene_id and seen.setdefault(info.scene_id, info.split) != info.split:
            raise DatasetError(
                f"{dataset.root}: scene {info.scene_id!r} is in splits {seen[info.scene_id]!r} and "
                f"{info.split!r} (frame {fid})"
            )
