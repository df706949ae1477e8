"""``agninav demo``: the most complete pipeline that exists so far, on built-in data.

1. Renders the built-in sample room from the camera of every built-in robot (DMR1-DMR5), labels each frame
   with that robot's H_max (column-min) and with the center-row baseline, and writes label files and
   pictures.
2. Generates a small synthetic dataset of procedural scenes with MuJoCo and writes its statistics table
   and contact sheet.

The closed-loop demo replaces this once perception and planning exist.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from agninav.config import BUILTIN_ROBOTS, load_robot
from agninav.data.format import Dataset, DatasetWriter
from agninav.data.sample import render_sample_frame
from agninav.labeling import LabelJob, label_dataset, label_frame, plot_frame
from agninav.labels import ScanLabels


def write_sample_dataset(out: str | os.PathLike, robots: tuple[str, ...] = BUILTIN_ROBOTS, seed: int = 0) -> Dataset:
    """A dataset with one sample-room frame per robot, seen from that robot's camera (frame id = robot)."""
    writer = DatasetWriter(out, name="agninav-sample", description="Built-in sample room, one frame per robot camera")
    for i, name in enumerate(robots):
        robot = load_robot(name)
        writer.write(render_sample_frame(robot.camera, frame_id=name, seed=seed + i))
    return Dataset(out)


def missed_by_baseline(labels: ScanLabels, baseline: ScanLabels, margin_m: float = 0.25) -> np.ndarray:
    """(W,) bool: columns where ``labels`` has an obstacle that ``baseline`` misses or puts farther than
    its range + ``margin_m`` (the FN rule of DESIGN.md section 5)."""
    obstacle = labels.state == 1
    with np.errstate(invalid="ignore"):
        farther = ~(baseline.range <= labels.range + margin_m)
    return obstacle & farther


def run_demo(out: str | os.PathLike, seed: int = 0) -> list[str]:
    """Write the sample dataset, per-robot labels and pictures under ``out``; return summary lines."""
    out = Path(out)
    dataset = write_sample_dataset(out / "dataset", seed=seed)
    lines = [
        "| robot | H_max (m) | z_cam (m) | obstacle | free | unknown | missed by center-row | picture |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name in dataset.frame_ids:
        robot = load_robot(name)
        frame = dataset.frame(name)
        h = robot.embodiment.h_max
        labels, scan = label_frame(frame, LabelJob(h_max=h))
        baseline, baseline_scan = label_frame(frame, LabelJob(h_max=None, strategy="center-row"))
        picture = out / "pictures" / f"{name}_colmin.png"
        plot_frame(picture, frame, labels, scan, robot.embodiment, f"{name}: column-min")
        plot_frame(
            out / "pictures" / f"{name}_center_row.png",
            frame,
            baseline,
            baseline_scan,
            robot.embodiment,
            f"{name}: center-row baseline",
        )
        n = {s: int((labels.state == s).sum()) for s in (1, 0, -1)}
        lines.append(
            f"| {name} | {h:.2f} | {robot.camera.mount.z_cam:.2f} | {n[1]} | {n[0]} | {n[-1]} | "
            f"{int(missed_by_baseline(labels, baseline).sum())} | {picture} |"
        )
    # A training-style label: the tall robot's frame labelled for a short robot. The camera (0.90 m) is above
    # H_max (0.42 m), so the band near the robot is not visible: the blind depth shows where it starts.
    frame = dataset.frame("dmr5")
    labels, scan = label_frame(frame, LabelJob(h_max=0.42))
    plot_frame(
        out / "pictures" / "dmr5_camera_h0.42_colmin.png",
        frame,
        labels,
        scan,
        load_robot("dmr1").embodiment,
        "dmr5 camera, H_max of dmr1: column-min",
    )
    label_dataset(dataset, LabelJob(h_max=0.42), out / "labels_h0.42.npz", progress=False)
    lines += ["", *synthetic_demo(out / "synth", seed=seed)]
    return lines


def synthetic_demo(out: Path, seed: int = 0) -> list[str]:
    """A 4-scene synthetic dataset with its statistics table and contact sheet."""
    from agninav.data.stats import dataset_stats
    from agninav.sim.synth import SynthConfig, synthesize
    from agninav.viz import contact_sheet

    synthesize(SynthConfig(out=str(out), scenes=4, frames_per_scene=3, seed=seed), progress=False)
    synthetic = Dataset(out)
    contact_sheet(out / "contact_sheet.png", [synthetic.frame(f) for f in synthetic.frame_ids[::2]])
    return [
        f"Synthetic dataset {out} ({len(synthetic)} frames), contact sheet {out / 'contact_sheet.png'}:",
        "",
        dataset_stats(synthetic, progress=False).table(),
    ]
