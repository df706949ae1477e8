"""Dataset statistics: frames per camera height, and how often labels depend on H_max, per hazard class.

The hazard class of a column is that of the object that sets its label (through the segmentation and
the scene description, where the dataset has them). A column "changes" when its label differs between
consecutive H_max values of the sweep (state, or depth by more than ``tolerance_m``); the change is
attributed to the obstacle that appears at the higher H_max, or to "visibility" when only the free /
unknown state changes.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import asdict, dataclass, field

import numpy as np
from tqdm import tqdm

from agninav.data.format import Dataset, Frame, depth_for_labels
from agninav.geometry import level_canvas, level_sources, rectify_depth, take_levelled
from agninav.labels import OBSTACLE, LabelParams, column_min, column_min_rows

H_SWEEP = (0.20, 0.42, 0.60, 0.90)
CLASSES = ("overhanging", "low-lying", "ordinary", "visibility", "unattributed")


@dataclass
class DatasetStats:
    """Counts gathered over a dataset."""

    frames_by_height: Counter = field(default_factory=Counter)
    scenes_by_split: dict[str, set] = field(default_factory=dict)
    columns: int = 0
    changed: Counter = field(default_factory=Counter)
    """Changed columns per class of :data:`CLASSES`."""
    obstacle_at_top: Counter = field(default_factory=Counter)
    """Obstacle columns at the largest H_max of the sweep, per hazard class."""

    def table(self) -> str:
        """The statistics as markdown tables."""
        lines = ["| camera height (m) | frames |", "|---|---|"]
        lines += [f"| {h:.2f} | {n} |" for h, n in sorted(self.frames_by_height.items())]
        lines.append(f"| all | {sum(self.frames_by_height.values())} |")
        lines += ["", "| split | scenes |", "|---|---|"]
        lines += [f"| {s} | {len(ids)} |" for s, ids in sorted(self.scenes_by_split.items())]
        total_changed = sum(self.changed.values())
        lines += [
            "",
            f"Columns whose label changes between H_max = {', '.join(f'{h:.2f}' for h in H_SWEEP)} m "
            f"({self.columns:,} columns in all):",
            "",
            "| cause | obstacle columns at H_max 0.90 | changed columns | share of all columns |",
            "|---|---|---|---|",
        ]
        for c in CLASSES:
            top = self.obstacle_at_top.get(c, "") if c in ("overhanging", "low-lying", "ordinary") else "-"
            lines.append(f"| {c} | {top} | {self.changed[c]:,} | {self.changed[c] / max(1, self.columns):.1%} |")
        lines.append(f"| **all** | | {total_changed:,} | {total_changed / max(1, self.columns):.1%} |")
        return "\n".join(lines)


def hazard_table(dataset: Dataset, scene_id: str, cache: dict) -> list[str] | None:
    if scene_id not in cache:
        text = dataset.scene_description(scene_id)
        cache[scene_id] = [p["hazard"] for p in json.loads(text)["primitives"]] if text else None
    return cache[scene_id]


def level_frame(frame: Frame):
    """Depth, mask, segment and camera of the frame in the level frame (on the canvas every measured ray
    reaches, as the labels: :func:`agninav.geometry.level_canvas`)."""
    if frame.camera.mount.is_level:
        return frame.depth, frame.ground_mask, frame.segment, frame.camera
    depth, mask, camera = rectify_depth(frame.depth, frame.ground_mask, frame.camera, level=level_canvas(frame.camera))
    segment = frame.segment
    if segment is not None:  # each level pixel's object is that of the measured pixel whose depth it took
        source = level_sources(frame.depth, frame.camera, camera.intrinsics)[0]
        segment = take_levelled(segment, source, 0).astype(segment.dtype)
    return depth, mask, segment, camera


def column_hazards(depth, mask, segment, camera, hazards: list[str] | None, h_max: float, params: LabelParams):
    """(W,) hazard class of the object setting each column's label at ``h_max`` (level-frame inputs).

    "unattributed" where the frame has no segmentation or its scene no description, or where no object
    sets the label.
    """
    if segment is None or hazards is None:
        return np.full(camera.intrinsics.width, "unattributed", dtype=object)
    rows = column_min_rows(depth, mask, camera, h_max, r_min=params.r_min, r_max=params.r_max)
    ids = np.where(rows >= 0, segment[np.maximum(rows, 0), np.arange(len(rows))].astype(int) - 2, -1)
    table = np.array([*hazards, "unattributed"], dtype=object)
    return table[np.where((ids >= 0) & (ids < len(hazards)), ids, len(hazards))]


def frame_changes(frame: Frame, hazards: list[str] | None, params: LabelParams) -> tuple[Counter, Counter, int]:
    """(changed columns per cause, obstacle columns at the top H_max per class, number of columns)."""
    depth, mask, segment, camera = level_frame(frame)
    # From the frame itself: column_min levels it, counting only the rows its rays reach.
    depth_labels = depth_for_labels(frame)
    labels = [column_min(depth_labels, frame.ground_mask, frame.camera, h, **asdict(params)) for h in H_SWEEP]

    def cause_of(h_max: float) -> np.ndarray:
        return column_hazards(depth, mask, segment, camera, hazards, h_max, params)

    changed, top = Counter(), Counter()
    attributed = np.zeros(camera.intrinsics.width, bool)
    for lo, hi, h in zip(labels[:-1], labels[1:], H_SWEEP[1:], strict=True):
        with np.errstate(invalid="ignore"):
            depth_moved = (lo.state == OBSTACLE) & (hi.state == OBSTACLE) & (np.abs(lo.z - hi.z) > 0.05)
        differs = (lo.state != hi.state) | depth_moved
        new = differs & ~attributed
        if new.any():
            obstacle = new & (hi.state == OBSTACLE)
            changed.update(cause_of(h)[obstacle].tolist())
            changed["visibility"] += int((new & ~obstacle).sum())
            attributed |= new
    at_top = labels[-1].state == OBSTACLE
    top.update(cause_of(H_SWEEP[-1])[at_top].tolist())
    return changed, top, camera.intrinsics.width


def dataset_stats(dataset: Dataset, params: LabelParams | None = None, *, progress: bool = True) -> DatasetStats:
    """Statistics of every frame of ``dataset``."""
    params = params or LabelParams()
    stats, cache = DatasetStats(), {}
    for fid in tqdm(dataset.frame_ids, desc="stats", unit="frame", disable=not progress):
        frame = dataset.frame(fid)
        stats.frames_by_height[round(frame.camera.mount.z_cam, 2)] += 1
        stats.scenes_by_split.setdefault(frame.split, set()).add(frame.scene_id)
        changed, top, width = frame_changes(frame, hazard_table(dataset, frame.scene_id, cache), params)
        stats.changed.update(changed)
        stats.obstacle_at_top.update(top)
        stats.columns += width
    return stats
