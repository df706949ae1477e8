"""Labelling whole datasets: one strategy over every frame, one label file, optional pictures."""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

from tqdm import tqdm

from agninav.config import Embodiment
from agninav.data.format import Dataset, Frame
from agninav.data.labelfile import save_labels
from agninav.errors import InputError
from agninav.geometry import rectify_image
from agninav.labels import EmptyDepthError, LabelParams, ScanLabels, center_row, column_min
from agninav.scan import LaserScan, labels_to_laser_scan
from agninav.viz import plot_labels

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LabelJob:
    """What to label and how (the ``agninav labels`` options)."""

    h_max: float | None
    """H_max in metres for ``colmin``; unused by ``center-row``."""
    strategy: str = "colmin"
    """``colmin`` (the paper's column-minimum) or ``center-row`` (the baseline)."""
    params: LabelParams = field(default_factory=LabelParams)
    scan_height: int = 1
    """Rows of the center-row band."""
    strict: bool = False
    """Fail on a frame without valid depth instead of labelling it all unknown."""


def _colmin(frame: Frame, job: LabelJob) -> ScanLabels:
    p = job.params
    return column_min(
        frame.depth,
        frame.ground_mask,
        frame.camera,
        job.h_max,
        r_min=p.r_min,
        r_max=p.r_max,
        eta_d=p.eta_d,
        eta_o=p.eta_o,
        strict=job.strict,
    )


def _center_row(frame: Frame, job: LabelJob) -> ScanLabels:
    return center_row(
        frame.depth, frame.camera, scan_height=job.scan_height, r_min=job.params.r_min, r_max=job.params.r_max
    )


STRATEGIES: dict[str, Callable[[Frame, LabelJob], ScanLabels]] = {"colmin": _colmin, "center-row": _center_row}
"""Label strategies by name."""


def label_frame(frame: Frame, job: LabelJob) -> tuple[ScanLabels, LaserScan]:
    """Labels of one frame and their LaserScan in the base frame."""
    try:
        strategy = STRATEGIES[job.strategy]
    except KeyError:
        raise InputError(f"strategy = {job.strategy!r}: choose one of {sorted(STRATEGIES)}") from None
    labels = strategy(frame, job)
    scan = labels_to_laser_scan(labels, frame.camera.levelled(), range_min=job.params.r_min, range_max=job.params.r_max)
    return labels, scan


def plot_frame(
    path: str | os.PathLike,
    frame: Frame,
    labels: ScanLabels,
    scan: LaserScan,
    embodiment: Embodiment | None,
    title: str,
) -> None:
    """Picture of one frame's labels (the image is rectified to the level frame when it is tilted)."""
    rgb, mount = frame.rgb, frame.camera.mount
    if not mount.is_level:
        rgb = rectify_image(rgb, frame.camera.intrinsics, mount.pitch, mount.roll)
    plot_labels(path, rgb, labels, scan, frame.camera.levelled(), embodiment=embodiment, title=title)


def label_dataset(
    dataset: Dataset,
    job: LabelJob,
    out: str | os.PathLike,
    *,
    plot_dir: str | os.PathLike | None = None,
    embodiment: Embodiment | None = None,
    progress: bool = True,
) -> dict[str, int]:
    """Label every frame of ``dataset`` into the label file ``out``; optionally one PNG per frame.

    Returns:
        Counts of obstacle / free / unknown columns and of frames without valid depth.
    """
    frame_ids, all_labels = [], []
    counts = {"frames": 0, "obstacle": 0, "free": 0, "unknown": 0, "empty_frames": 0}
    if plot_dir is not None:
        Path(plot_dir).mkdir(parents=True, exist_ok=True)
    for frame in tqdm(dataset, total=len(dataset), desc="labels", unit="frame", disable=not progress):
        try:
            labels, scan = label_frame(frame, job)
        except EmptyDepthError as exc:
            raise EmptyDepthError(f"{dataset.root}: frame {frame.frame_id}: {exc}") from None
        if not (frame.depth > 0).any():
            counts["empty_frames"] += 1
            log.warning("frame %s has no valid depth: labelled all unknown", frame.frame_id)
        frame_ids.append(frame.frame_id)
        all_labels.append(labels)
        counts["frames"] += 1
        for state, name in ((1, "obstacle"), (0, "free"), (-1, "unknown")):
            counts[name] += int((labels.state == state).sum())
        if plot_dir is not None:
            title = f"{frame.frame_id} ({job.strategy})"
            plot_frame(Path(plot_dir) / f"{frame.frame_id}.png", frame, labels, scan, embodiment, title)
    meta = {"strategy": job.strategy, "h_max": job.h_max, "params": asdict(job.params), "dataset": str(dataset.root)}
    if job.strategy == "center-row":
        meta["scan_height"] = job.scan_height
    save_labels(out, frame_ids, all_labels, meta)
    return counts
