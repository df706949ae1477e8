"""Labelling whole datasets: one strategy over every frame, one label file, optional pictures."""

from __future__ import annotations

import logging
import os
import shutil
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

from tqdm import tqdm

from agninav.config import Embodiment
from agninav.data.format import Dataset, Frame, depth_for_labels
from agninav.data.labelfile import save_labels
from agninav.errors import DatasetError, InputError
from agninav.geometry import level_view
from agninav.labels import EmptyDepthError, LabelParams, ScanLabels, center_row, check_h_max, column_min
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
    """Stop at the first frame that cannot be read or has no valid depth, instead of skipping it (unreadable)
    or labelling it all unknown (no depth)."""


def _colmin(frame: Frame, job: LabelJob) -> ScanLabels:
    p = job.params
    return column_min(
        depth_for_labels(frame),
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
    """Picture of one frame's labels (a tilted frame's image levelled onto the canvas its labels lie on)."""
    rgb, camera = level_view(frame.rgb, frame.camera)
    plot_labels(path, rgb, labels, scan, camera, embodiment=embodiment, title=title)


def label_dataset(
    dataset: Dataset,
    job: LabelJob,
    out: str | os.PathLike,
    *,
    plot_dir: str | os.PathLike | None = None,
    embodiment: Embodiment | None = None,
    progress: bool = True,
) -> dict[str, int | dict[str, int]]:
    """Label every frame of ``dataset`` into the label file ``out``; optionally one PNG per frame.

    A frame that cannot be read or labelled is skipped, logged and counted by reason (``job.strict``: the
    run stops at it instead, and the pictures of the run are removed again). No frame labelled is an error.

    Returns:
        Counts of frames, of obstacle / free / unknown columns, of frames without valid depth, and the
        skipped frames per reason (``skipped``).
    """
    if job.strategy == "colmin":
        check_h_max(job.h_max)  # a wrong job is one error, not a skip per frame
    frame_ids, all_labels = [], []
    counts = {"frames": 0, "obstacle": 0, "free": 0, "unknown": 0, "empty_frames": 0}
    skipped: Counter[str] = Counter()
    plot_dir = Path(plot_dir) if plot_dir is not None else None
    made_plot_dir = plot_dir is not None and not plot_dir.exists()
    try:
        if plot_dir is not None:
            plot_dir.mkdir(parents=True, exist_ok=True)
        for frame_id in tqdm(dataset.frame_ids, desc="labels", unit="frame", disable=not progress):
            try:
                frame = dataset.frame(frame_id)
                labels, scan = label_frame(frame, job)
            except (DatasetError, InputError) as exc:
                if job.strict:
                    raise type(exc)(f"{dataset.root}: frame {frame_id}: {exc}") from None
                reason = "no valid depth" if isinstance(exc, EmptyDepthError) else type(exc).__name__
                skipped[reason] += 1
                log.warning("skipping frame %s: %s", frame_id, exc)
                continue
            if not (frame.depth > 0).any():
                counts["empty_frames"] += 1
                log.warning("frame %s has no valid depth: labelled all unknown", frame_id)
            frame_ids.append(frame_id)
            all_labels.append(labels)
            counts["frames"] += 1
            for state, name in ((1, "obstacle"), (0, "free"), (-1, "unknown")):
                counts[name] += int((labels.state == state).sum())
            if plot_dir is not None:
                plot_frame(
                    plot_dir / f"{frame_id}.png", frame, labels, scan, embodiment, f"{frame_id} ({job.strategy})"
                )
        if not frame_ids:
            reasons = ", ".join(f"{n} {r}" for r, n in skipped.items()) or "the dataset has no frames"
            raise DatasetError(f"{dataset.root}: no frame could be labelled ({reasons})")
    except BaseException:
        if made_plot_dir:
            shutil.rmtree(plot_dir, ignore_errors=True)
        raise
    meta = {"strategy": job.strategy, "h_max": job.h_max, "params": asdict(job.params), "dataset": str(dataset.root)}
    if job.strategy == "center-row":
        meta["scan_height"] = job.scan_height
    save_labels(out, frame_ids, all_labels, meta)
    return {**counts, "skipped": dict(skipped)}
