"""``agninav evaluate perception``: scan accuracy of an I2S model on a held-out split (DESIGN.md section 5).

Per H_max of a list, on the network's W_s scan columns (labels grouped as in training), over columns with
a supervised label: scan MAE and p95 over labelled obstacle columns (a column predicted free counts as
r_max), FN rate per hazard class (overhanging, low-lying, ordinary: labelled obstacle predicted free or
farther than r* + 0.25 m), FP rate (labelled free predicted as obstacle), and the conditioning
diagnostic: of the columns whose state differs between two heights (0.30 and 0.85 m by default), the
share predicted right at both. Latency is the median of the whole predict call (image in, LaserScan out).

A multi-frame model reads each drive's frames in order with their recorded odometry (``motion="true"``), as a
robot would; its ablations are ``"none"`` (no odometry: the single-frame answer) and ``"shuffled"`` (each
drive given another drive's odometry: motion of the right size but not its own, so any gain that survives does
not come from the motion).
"""

from __future__ import annotations

import math
import os
import time
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

from agninav.atomic import atomic_output
from agninav.data.format import Dataset, depth_for_labels
from agninav.data.stats import column_hazards, hazard_table, level_frame
from agninav.errors import DatasetError, InputError
from agninav.labels import LabelParams, LabelStore, ScanLabels
from agninav.perception.data import group_columns, nearest_in_groups, prepare_image
from agninav.perception.predict import I2SPredictor, Prediction

HAZARDS = ("overhanging", "low-lying", "ordinary")
FN_MARGIN_M = 0.25
MOTIONS = ("true", "none", "shuffled")
"""What a multi-frame model is told of the motion between frames (see the module docstring)."""


@dataclass
class PerceptionReport:
    """Accumulated errors of one model on one split."""

    heights: tuple[float, ...]
    pair: tuple[float, float]
    errors: dict[float, list] = field(default_factory=lambda: defaultdict(list))
    fn: dict[tuple[float, str], list] = field(default_factory=lambda: defaultdict(lambda: [0, 0]))
    fp: dict[float, list] = field(default_factory=lambda: defaultdict(lambda: [0, 0]))
    pair_right: list = field(default_factory=lambda: [0, 0])
    latency_ms: list = field(default_factory=list)
    frames: int = 0

    def add(
        self, pred: Prediction, labels: ScanLabels, classes: np.ndarray, tau: float, *, counted: bool = True
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Count one prediction against the labels of its frame at ``pred.h_max``.

        Args:
            pred: the model's output for the frame.
            labels: the frame's column-min labels at the same H_max (image columns; grouped here as in training).
            classes: (W,) hazard class of each image column's label (:func:`agninav.data.stats.column_hazards`).
            tau: the validity threshold.
            counted: add to the MAE, FN and FP counts (False: only return the states, for the diagnostic).

        Returns:
            Per scan column: predicted right, supervised, labelled obstacle (for the conditioning diagnostic).
        """
        columns = len(pred.z)
        r_max = pred.laser_scan.range_max
        valid, z, x, supervised = group_columns(labels, columns)
        cls = classes[nearest_in_groups(labels, columns)]
        says_obstacle = pred.validity >= tau
        r_pred = np.where(says_obstacle, np.minimum(np.hypot(pred.x, pred.z), r_max), r_max)
        r_true = np.hypot(x, z)
        obstacle = (valid > 0) & (supervised > 0)
        free = (valid == 0) & (supervised > 0)
        right = np.where(obstacle, says_obstacle, np.where(free, ~says_obstacle, False))
        if counted:
            h = pred.h_max
            self.errors[h].extend(np.abs(r_pred - r_true)[obstacle].tolist())
            missed = obstacle & (~says_obstacle | (r_pred > r_true + FN_MARGIN_M))
            for c in HAZARDS:
                self.fn[(h, c)][0] += int((missed & (cls == c)).sum())
                self.fn[(h, c)][1] += int((obstacle & (cls == c)).sum())
            self.fp[h][0] += int((free & says_obstacle).sum())
            self.fp[h][1] += int(free.sum())
        return right, supervised > 0, valid > 0

    def table(self, name: str = "I2S") -> str:
        """Markdown: one row per H_max and one for all."""
        head = "| model | H_max (m) | MAE (m) | p95 (m) | " + " | ".join(f"FN {h}" for h in HAZARDS) + " | FP |"
        lines = [head, "|" + "---|" * (5 + len(HAZARDS))]
        for h in (*self.heights, None):
            keys = self.heights if h is None else (h,)
            err = np.concatenate([np.asarray(self.errors[k], np.float64) for k in keys] or [np.zeros(0)])
            mae = f"{err.mean():.3f}" if len(err) else "n/a"
            p95 = f"{np.percentile(err, 95):.3f}" if len(err) else "n/a"
            fns = []
            for c in HAZARDS:
                bad, n = (sum(self.fn[(k, c)][i] for k in keys) for i in (0, 1))
                fns.append(f"{bad / n:.1%} ({n})" if n else "n/a")
            bad, n = (sum(self.fp[k][i] for k in keys) for i in (0, 1))
            label = "all" if h is None else f"{h:.2f}"
            fp = f"{bad / n:.1%}" if n else "n/a"  # no labelled free column: no rate, not 0 %
            lines.append(f"| {name} | {label} | {mae} | {p95} | " + " | ".join(fns) + f" | {fp} |")
        right, n = self.pair_right
        lines += [
            "",
            f"Conditioning: of {n} columns whose label differs between H_max {self.pair[0]:.2f} and "
            f"{self.pair[1]:.2f} m, {f'{right / n:.1%}' if n else 'n/a'} are predicted right at both.",
            f"Latency (image in, LaserScan out): median {np.median(self.latency_ms):.1f} ms, "
            f"p95 {np.percentile(self.latency_ms, 95):.1f} ms over {len(self.latency_ms)} calls; {self.frames} frames.",
        ]
        return "\n".join(lines)

    def summary(self) -> dict[str, float]:
        """Headline figures over every H_max: mae, p95, fn_<class>, fp, conditioning (NaN: nothing to count)."""
        err = np.concatenate([np.asarray(self.errors[k], np.float64) for k in self.heights])
        out = {"mae": float(err.mean()), "p95": float(np.percentile(err, 95))}
        for c in HAZARDS:
            bad, n = (sum(self.fn[(k, c)][i] for k in self.heights) for i in (0, 1))
            out[f"fn_{c}"] = bad / n if n else math.nan
        bad, n = (sum(self.fp[k][i] for k in self.heights) for i in (0, 1))
        out["fp"] = bad / n if n else math.nan
        right, n = self.pair_right
        out["conditioning"] = right / n if n else math.nan
        return out


def evaluate(
    predictor: I2SPredictor,
    data: str | os.PathLike,
    *,
    split: str | None = "test",
    heights: tuple[float, ...] = (0.30, 0.45, 0.60, 0.75, 0.85),
    pair: tuple[float, float] = (0.30, 0.85),
    limit: int = 0,
    params: LabelParams | None = None,
    progress: bool = True,
    motion: str = "true",
    seed: int = 0,
) -> PerceptionReport:
    """Evaluate ``predictor`` on a dataset split (``None``: every frame; see the module docstring; ``seed``: of the
    ``shuffled`` motion).

    Raises:
        DatasetError: an empty split. InputError: an unknown ``motion``.
    """
    if motion not in MOTIONS:
        raise InputError(f"motion = {motion!r}: must be one of {MOTIONS}")
    params = params or LabelParams()
    dataset = Dataset(data)
    ids = _frame_ids(dataset, split)[: limit or None]
    report = PerceptionReport(tuple(heights), tuple(pair))
    cache: dict = {}
    odometry = (
        _odometry({fid: dataset.info(fid).extra for fid in ids}, motion, seed) if predictor.config.history else {}
    )
    drive = None
    for fid in tqdm(ids, desc=f"evaluate {split}", unit="frame", disable=not progress):
        frame = dataset.frame(fid)
        sequence = frame.extra.get("sequence") or {}
        if sequence.get("id") != drive:
            predictor.reset_history()
            drive = sequence.get("id")
        store = LabelStore.from_frame(depth_for_labels(frame), frame.ground_mask, frame.camera, params)
        depth, mask, segment, camera = level_frame(frame)
        hazards = hazard_table(dataset, frame.scene_id, cache)
        state_right = {}
        for h in sorted({*heights, *pair}):
            started = time.perf_counter()
            pred = predictor.predict(frame.rgb, h, frame.camera, odometry=odometry.get(fid))
            report.latency_ms.append(1000 * (time.perf_counter() - started))
            classes = column_hazards(depth, mask, segment, camera, hazards, h, params)
            state_right[h] = report.add(pred, store.query(h), classes, predictor.tau, counted=h in heights)
        (right_a, known_a, a_obst), (right_b, known_b, b_obst) = state_right[pair[0]], state_right[pair[1]]
        differs = known_a & known_b & (a_obst != b_obst)
        report.pair_right[0] += int((differs & right_a & right_b).sum())
        report.pair_right[1] += int(differs.sum())
        report.frames += 1
    return report


def _odometry(extras: dict[str, dict], motion: str, seed: int) -> dict[str, list[float]]:
    """Per frame id (-> its ``extra`` metadata), the odometry a multi-frame model is given (none for
    ``motion="none"``)."""
    if motion == "none":
        return {}
    drives: dict[str, list[tuple[int, str]]] = defaultdict(list)
    for fid, extra in extras.items():
        sequence = extra.get("sequence")
        if sequence:
            drives[sequence["id"]].append((int(sequence["index"]), fid))
    own = {fid: extras[fid]["sequence"]["odometry"] for steps in drives.values() for _, fid in steps}
    if motion == "true":
        return own
    names = sorted(drives)
    donors = np.random.default_rng(seed).permutation(len(names))
    out = {}
    for name, donor in zip(names, donors, strict=True):
        mine, theirs = sorted(drives[name]), sorted(drives[names[donor]])
        for (_, fid), (_, other) in zip(mine, theirs, strict=False):  # frames beyond the donor's length get none
            out[fid] = own[other]
    return out


def _frame_ids(dataset: Dataset, split: str | None) -> list[str]:
    ids = dataset.frame_ids if split is None else dataset.splits()[split]
    if not ids:
        raise DatasetError(f"{dataset.root}: no frames in split {split!r}")
    return ids


def plot_sweep(
    path: str | os.PathLike,
    predictor: I2SPredictor,
    data: str | os.PathLike,
    *,
    split: str | None = "test",
    frames: int = 4,
    heights: tuple[float, ...] | None = None,
) -> None:
    """For a few frames: the image with the predicted boundary for each H_max (the conditioning sweep; default
    five heights over the model's trained range), and a top-down view of predicted (lines) vs labelled (dots)
    scans."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    dataset = Dataset(data)
    ids = _frame_ids(dataset, split)
    ids = ids[:: max(1, len(ids) // frames)][:frames]
    if heights is None:
        heights = tuple(round(float(h), 2) for h in np.linspace(*predictor.config.h_max_range, 5))
    fig, axes = plt.subplots(2, len(ids), figsize=(3.6 * len(ids), 6.4), squeeze=False)
    colours = plt.cm.viridis(np.linspace(0, 1, len(heights)))
    for col, fid in enumerate(ids):
        frame = dataset.frame(fid)
        store = LabelStore.from_frame(depth_for_labels(frame), frame.ground_mask, frame.camera)
        top, ax = axes[1, col], axes[0, col]
        # The boundaries are level-frame rows: draw them over the frame levelled and resized as the network sees it.
        image, net_camera = prepare_image(frame.rgb, frame.camera, predictor.config)
        ax.imshow(image)
        k = net_camera.intrinsics
        for h, colour in zip(heights, colours, strict=True):
            pred = predictor.predict(frame.rgb, h, frame.camera)
            c = predictor.config
            u = (np.arange(c.columns) + 0.5) * k.width / c.columns - 0.5
            z = np.where(pred.validity >= predictor.tau, pred.z, np.nan)
            # The row where the floor at depth z meets the image: the boundary drawn over the picture.
            v = k.cy + net_camera.mount.z_cam * k.fy / z
            ax.plot(u, np.clip(v, 0, k.height - 1), "-", color=colour, lw=1.2, label=f"{h:.1f} m")
            top.plot(pred.x[pred.validity >= predictor.tau], z[pred.validity >= predictor.tau], ".", ms=2, color=colour)
            labels = store.query(h)
            obst = labels.state == 1
            top.plot(labels.x[obst], labels.z[obst], "x", ms=2, color=colour, alpha=0.5)
        ax.set_title(f"{fid}\nz_cam {frame.camera.mount.z_cam:.2f} m", fontsize=7)
        ax.axis("off")
        top.set_xlabel("x (m, right)")
        top.set_ylabel("z (m, forward)")
        top.set_aspect("equal")
        top.set_xlim(-4, 4)
        top.set_ylim(0, 5)
    axes[0, 0].legend(fontsize=6, loc="lower left", title="H_max", title_fontsize=6)
    marks = [
        Line2D([], [], color="0.3", marker=".", ls="", label="predicted"),
        Line2D([], [], color="0.3", marker="x", ls="", alpha=0.5, label="labelled (column-min)"),
    ]
    axes[1, 0].legend(handles=marks, fontsize=6, loc="upper left", title="colour: H_max as above", title_fontsize=6)
    fig.suptitle("Predicted boundary per H_max (top); top-down, level optical frame (bottom)", fontsize=9)
    fig.tight_layout()
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)
