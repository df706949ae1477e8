"""Training samples for I2S: images at the network's resolution with column-min labels for any H_max.

Each frame of a dataset split is loaded once: the image is levelled (when the frame is pitched or rolled)
and resized to the network input with the intrinsics adjusted; its labels are kept as a
:class:`agninav.labels.LabelStore`, so a sample can carry labels for any H_max without the depth; a small
log-depth map feeds the auxiliary depth head. Labels of the frame's W image columns are grouped into the
network's W_s scan columns: a group is an obstacle when any of its columns is (its nearest one gives z
and x), free when all are free, unknown otherwise.

Per sample, the H_max values (``heights``) are drawn by :class:`HeightSampler`: the K bin edges for the
height-bin head, or a pair of heights for the concatenation head, the second chosen with probability
``change_prob`` across one of the frame's label breakpoints, so that columns whose label depends on H_max
weigh in the loss (the FACTS' first experiment: only ~10 % of columns depend on H_max at all).

For a multi-frame model (``config.history`` N > 0) a sample also carries up to N earlier frames of the same
drive (``agninav synth --sequence-length``: ``extra["sequence"]`` of ``docs/dataset.md``) with their cameras'
poses relative to the current one, from the recorded odometry (:mod:`agninav.perception.stereo`). Which earlier
frames depends on (seed, epoch, index); with probability :data:`NO_HISTORY_PROB`, and for the first frame of
a drive or a frame without a drive, there are none: the single-frame case the model must still answer.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch
from tqdm import tqdm

from agninav.config import CalibratedCamera, PinholeCamera
from agninav.data.format import Dataset, depth_for_labels
from agninav.errors import DatasetError
from agninav.geometry import network_canvas, rectify_depth, rectify_image
from agninav.labels import FREE, OBSTACLE, LabelParams, LabelStore, ScanLabels, center_row
from agninav.perception.config import CameraInput, I2SConfig
from agninav.perception.stereo import camera_pose, relative_pose

NO_HISTORY_PROB = 0.15
"""Share of training samples shown without their earlier frames, so the model keeps its single-frame answer."""


def network_camera(camera: CalibratedCamera, config: I2SConfig) -> CalibratedCamera:
    """The camera resized to the network input (levelled cameras only)."""
    k = camera.intrinsics.resized(config.image_width, config.image_height)
    return CalibratedCamera(k, camera.mount)


def camera_vector(camera: CalibratedCamera) -> np.ndarray:
    """(5,) float32 fx, fy, cx, cy, z_cam: the ``camera`` input of :class:`agninav.perception.model.I2S`
    (:class:`~agninav.perception.config.CameraInput`)."""
    k = camera.intrinsics
    return np.array([k.fx, k.fy, k.cx, k.cy, camera.mount.z_cam], np.float32)  # CameraInput's order


def input_canvas(camera: CalibratedCamera, config: I2SConfig) -> PinholeCamera:
    """Intrinsics of the level image ``camera``'s frames are warped onto before the resize to the input."""
    return network_canvas(camera) if config.input_canvas == "measured-rays" else camera.intrinsics


def prepare_image(rgb: np.ndarray, camera: CalibratedCamera, config: I2SConfig) -> tuple[np.ndarray, CalibratedCamera]:
    """Level (when tilted, onto the config's ``input_canvas``) and resize an (H, W, 3) uint8 RGB image -> (image at
    network size, its camera)."""
    if not camera.mount.is_level:
        m = camera.mount
        # Black wedges at the borders read as near obstacles to a network trained on level frames (in the
        # closed loop FP rose from 7 % to 28 % at 3-4 deg of gait tilt); copied edge pixels do not.
        level = input_canvas(camera, config)
        rgb = rectify_image(rgb, camera.intrinsics, m.pitch, m.roll, replicate_border=True, level=level)
        camera = CalibratedCamera(level, camera.levelled().mount)
    size = (config.image_width, config.image_height)
    if rgb.shape[1::-1] != size:
        rgb = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)
    return rgb, network_camera(camera, config)


def column_groups(width: int, columns: int) -> np.ndarray:
    """(width,) scan column of each of ``width`` image columns: the one its pixel centre falls in when the image
    is resized to the network's width (intrinsics scaled with it, so azimuth order and edges are kept).

    Raises:
        DatasetError: fewer image columns than scan columns.
    """
    if width < columns:
        raise DatasetError(f"labels of {width} columns are fewer than the {columns} scan columns")
    return np.minimum(((np.arange(width) + 0.5) * columns / width).astype(np.int64), columns - 1)


def nearest_in_groups(labels: ScanLabels, columns: int) -> np.ndarray:
    """(columns,) index of the image column whose obstacle is nearest in each scan column's group (the first
    of the group where none is)."""
    groups = column_groups(labels.width, columns)
    z = np.where(labels.state == OBSTACLE, labels.z, np.inf)
    order = np.lexsort((z, groups))  # stable: of equal depths the leftmost, as argmin
    return order[np.flatnonzero(np.r_[True, groups[order][1:] != groups[order][:-1]])]


def group_columns(labels: ScanLabels, columns: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Image-column labels of any width -> (validity, z, x, supervised) per scan column group, each (columns,)
    float32: a group is an obstacle at its nearest obstacle's point if any of its columns is one, free if all
    are free (:func:`column_groups` says which image columns form a group)."""
    groups = column_groups(labels.width, columns)
    starts = np.flatnonzero(np.r_[True, groups[1:] != groups[:-1]])
    nearest = nearest_in_groups(labels, columns)
    obstacle = np.logical_or.reduceat(labels.state == OBSTACLE, starts)
    free = np.logical_and.reduceat(labels.state == FREE, starts)
    z_group = np.where(obstacle, labels.z[nearest], 0.0)
    x_group = np.where(obstacle, labels.x[nearest], 0.0)
    return (
        obstacle.astype(np.float32),
        np.nan_to_num(z_group).astype(np.float32),
        np.nan_to_num(x_group).astype(np.float32),
        (obstacle | free).astype(np.float32),
    )


def _log_depth_map(depth: np.ndarray, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) mean log depth over valid pixels per cell, and a mask of cells with any valid pixel."""
    valid = (depth > 0).astype(np.float32)
    log_depth = np.where(depth > 0, np.log(np.maximum(depth, 1e-3)), 0.0).astype(np.float32)
    total = cv2.resize(log_depth, size[::-1], interpolation=cv2.INTER_AREA)
    count = cv2.resize(valid, size[::-1], interpolation=cv2.INTER_AREA)
    return (total / np.maximum(count, 1e-6)).astype(np.float32), (count > 0.25).astype(np.float32)


@dataclass(frozen=True)
class HeightSampler:
    """How the H_max values of a sample are drawn."""

    mode: str = "pair"
    """``pair`` (two heights, for ``concat``), ``bins`` (the bin edges), or ``fixed`` (single-height ablation)."""
    low: float = 0.20
    high: float = 0.90
    change_prob: float = 0.5
    fixed: float = 0.60

    def draw(self, rng: np.random.Generator, store: LabelStore, edges: tuple[float, ...]) -> np.ndarray:
        if self.mode == "bins":
            return np.asarray(edges, np.float32)
        if self.mode == "fixed":
            return np.full(2, self.fixed, np.float32)
        h1 = rng.uniform(self.low, self.high)
        steps = store.obstacle_h[(store.obstacle_h > self.low) & (store.obstacle_h < self.high)]
        if len(steps) and rng.random() < self.change_prob:
            step = float(rng.choice(steps))
            h1 = rng.uniform(self.low, step)
            h2 = rng.uniform(step, self.high)
        else:
            h2 = rng.uniform(self.low, self.high)
        return np.array([h1, h2], np.float32)


class ScanSamples(torch.utils.data.Dataset):
    """The frames of one split as I2S training samples (held in memory; see the module docstring).

    Args:
        root: dataset folder (``docs/dataset.md``).
        split: ``train``, ``val`` or ``test``.
        config: the network configuration (input size, columns, bins).
        heights: how H_max is drawn per sample.
        augment: photometric jitter and horizontal flips (training).
        seed: augmentation and height draws depend only on (seed, epoch, index): a resumed run repeats them.
        limit: use only the first ``limit`` frames (0 = all).
        label_rule: ``colmin`` (the paper's height-conditioned labels) or ``centerrow`` (the label ablation:
            the centre-row rule of depthimage_to_laserscan, the same for every H_max).
    """

    def __init__(
        self,
        root: str,
        split: str,
        config: I2SConfig,
        heights: HeightSampler | None = None,
        *,
        augment: bool = False,
        seed: int = 0,
        limit: int = 0,
        params: LabelParams | None = None,
        progress: bool = True,
        label_rule: str = "colmin",
    ) -> None:
        if label_rule not in ("colmin", "centerrow"):
            raise DatasetError(f"label_rule = {label_rule!r}: must be colmin or centerrow")
        dataset = Dataset(root)
        ids = dataset.splits()[split]
        if limit:
            ids = ids[:limit]
        if not ids:
            raise DatasetError(f"{root}: no frames in split {split!r}")
        self.config, self.heights, self.augment, self.seed = config, heights or HeightSampler(), augment, seed
        self.epoch = 0
        self.frame_ids = ids
        self.images, self.cameras, self.stores, self.depths, self.depth_masks = [], [], [], [], []
        self.center_rows: list[tuple] = []
        self.drive_of: list[tuple[str, int] | None] = []  # (drive id, frame index in it)
        self.odometry_poses: list[np.ndarray | None] = []  # the camera's planar pose in the drive's odometry frame
        # The depth baselines learn depth at the input resolution; I2S's auxiliary head at twice the patch grid.
        dense = config.head == "depth"
        depth_size = (
            (config.image_height, config.image_width) if dense else (2 * config.patch_grid[0], 2 * config.patch_grid[1])
        )
        params = params or LabelParams()
        for fid in tqdm(ids, desc=f"load {split}", unit="frame", disable=not progress):
            frame = dataset.frame(fid)
            store = LabelStore.from_frame(depth_for_labels(frame), frame.ground_mask, frame.camera, params)
            if store.camera.intrinsics.width < config.columns:  # labels of any wider image group by azimuth
                raise DatasetError(
                    f"{root}/frames/{fid}.json: image width {store.camera.intrinsics.width} is below the "
                    f"network's {config.columns} scan columns"
                )
            if label_rule == "centerrow":
                level_depth = rectify_depth(frame.depth, frame.ground_mask, frame.camera)[0]
                rows = center_row(level_depth, frame.camera.levelled(), r_min=params.r_min, r_max=params.r_max)
                self.center_rows.append(group_columns(rows, config.columns))
            image, camera = prepare_image(frame.rgb, frame.camera, config)
            # The auxiliary depth target lies on the level image the network sees.
            depth = rectify_depth(
                frame.depth, frame.ground_mask, frame.camera, level=input_canvas(frame.camera, config)
            )[0]
            log_depth, mask = _log_depth_map(depth, depth_size)
            sequence = frame.extra.get("sequence")
            if sequence:
                self.drive_of.append((str(sequence["id"]), int(sequence["index"])))
                self.odometry_poses.append(camera_pose(np.asarray(sequence["odometry"]), frame.camera.mount.x_cam))
            else:
                self.drive_of.append(None)
                self.odometry_poses.append(None)
            self.images.append(image)
            self.cameras.append(camera_vector(camera))
            self.stores.append(store)
            self.depths.append(log_depth)
            self.depth_masks.append(mask)

        self.earlier = self._earlier_frames() if config.history else []

    def _earlier_frames(self) -> list[list[int]]:
        """Per frame, the indices of the loaded frames of its drive that come before it."""
        drives: dict[str, list[tuple[int, int]]] = {}
        for i, drive in enumerate(self.drive_of):
            if drive is not None:
                drives.setdefault(drive[0], []).append((drive[1], i))
        return [
            [] if drive is None else [j for k, j in sorted(drives[drive[0]]) if k < drive[1]] for drive in self.drive_of
        ]

    def __len__(self) -> int:
        return len(self.frame_ids)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        rng = np.random.default_rng((self.seed, self.epoch, index))
        store, camera = self.stores[index], self.cameras[index].copy()
        heights = self.heights.draw(rng, store, self.config.height_bins)
        if self.center_rows:
            targets = [self.center_rows[index]] * len(heights)
        else:
            targets = [group_columns(store.query(float(h)), self.config.columns) for h in heights]
        validity, z, x, supervised = (np.stack([t[i] for t in targets]) for i in range(4))
        image = self.images[index].astype(np.float32) / 255.0
        depth, depth_mask = self.depths[index], self.depth_masks[index]
        history = self._history(index, rng) if self.config.history else None
        if self.augment:
            image = _photometric(image, rng)
            if history is not None:
                history[0][:] = [_photometric(h, rng) for h in history[0]]
            if rng.random() < 0.5:  # mirror: columns reverse, x changes sign, c_x mirrors
                image, depth, depth_mask = image[:, ::-1], depth[:, ::-1], depth_mask[:, ::-1]
                validity, z, supervised = validity[:, ::-1], z[:, ::-1], supervised[:, ::-1]
                x = -x[:, ::-1]
                camera[CameraInput.CX] = self.config.image_width - 1 - camera[CameraInput.CX]
                if history is not None:  # the mirrored world: y and yaw change sign
                    history = (history[0][:, :, ::-1], history[1] * np.array([1, -1, -1], np.float32), history[2])
        sample = {
            "image": torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1))),
            "camera": torch.from_numpy(camera),
            "h_max": torch.from_numpy(heights),
            "validity": torch.from_numpy(np.ascontiguousarray(validity)),
            "z": torch.from_numpy(np.ascontiguousarray(z)),
            "x": torch.from_numpy(np.ascontiguousarray(x)),
            "supervised": torch.from_numpy(np.ascontiguousarray(supervised)),
            "depth": torch.from_numpy(np.ascontiguousarray(depth)),
            "depth_mask": torch.from_numpy(np.ascontiguousarray(depth_mask)),
        }
        if history is not None:
            images, poses, valid = history
            sample["history_images"] = torch.from_numpy(np.ascontiguousarray(images.transpose(0, 3, 1, 2)))
            sample["history_poses"] = torch.from_numpy(poses)
            sample["history_valid"] = torch.from_numpy(valid)
        return sample

    def _history(self, index: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(N, H, W, 3) earlier images in [0, 1], (N, 3) their cameras' poses relative to this frame's, (N,)
        validity; unused slots are zero."""
        n, c = self.config.history, self.config
        images = np.zeros((n, c.image_height, c.image_width, 3), np.float32)
        poses, valid = np.zeros((n, 3), np.float32), np.zeros(n, np.float32)
        earlier = self.earlier[index]
        if not earlier or (self.augment and rng.random() < NO_HISTORY_PROB):
            return images, poses, valid
        chosen = rng.choice(earlier, size=min(n, len(earlier)), replace=False) if self.augment else earlier[-n:]
        for slot, j in enumerate(chosen):
            images[slot] = self.images[j].astype(np.float32) / 255.0
            poses[slot] = relative_pose(self.odometry_poses[j], self.odometry_poses[index])
            valid[slot] = 1.0
        return images, poses, valid


def _photometric(image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Brightness, contrast, colour balance and noise jitter of an (H, W, 3) image in [0, 1]."""
    gain = rng.uniform(0.7, 1.3) * rng.uniform(0.9, 1.1, 3)
    mean = image.mean()
    image = (image - mean) * rng.uniform(0.7, 1.3) + mean
    image = image * gain + rng.normal(0.0, 0.02, image.shape)
    return np.clip(image, 0.0, 1.0).astype(np.float32)
