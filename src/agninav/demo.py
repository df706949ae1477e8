"""``agninav demo``: the most complete pipeline that exists so far, on built-in data.

1. Renders the built-in sample room from the camera of every built-in robot (DMR1-DMR5), labels each frame
   with that robot's H_max (column-min) and with the center-row baseline, and writes label files and
   pictures.
2. Generates a small synthetic dataset of procedural scenes with MuJoCo and writes its statistics table
   and contact sheet.
3. Runs the built-in I2S perception model on those frames for every robot's H_max: scans, the accuracy
   table and a picture of the boundary moving with H_max.
4. Closes the loop: each robot DMR1-DMR5 drives one route through the same held-out scene with the built-in
   I2S model and DRL-DCLP policy; prints the outcomes, writes the trajectory gallery and one MCAP bag per
   robot (camera image, scan, command, pose).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from agninav.config import BUILTIN_ROBOTS, load_robot
from agninav.data.format import Dataset, DatasetWriter
from agninav.data.sample import render_sample_frame
from agninav.errors import ConfigError
from agninav.labeling import LabelJob, label_dataset, label_frame, plot_frame
from agninav.labels import ScanLabels
from agninav.output import claim_output_dir


def write_sample_dataset(out: str | os.PathLike, robots: tuple[str, ...] = BUILTIN_ROBOTS, seed: int = 0) -> Dataset:
    """A dataset with one sample-room frame per robot, seen from that robot's camera (frame id = the profile's
    name, e.g. ``dmr1``, with any character a frame id cannot hold replaced by ``_``)."""
    profiles = [load_robot(name) for name in robots]  # every profile is checked before anything is written
    frame_ids = [re.sub(r"[^\w.-]+", "_", robot.name) for robot in profiles]
    if len(set(frame_ids)) != len(frame_ids):
        raise ConfigError(f"robots {list(robots)}: two profiles share a name ({frame_ids}); each frame needs its own")
    writer = DatasetWriter(out, name="agninav-sample", description="Built-in sample room, one frame per robot camera")
    for i, (robot, frame_id) in enumerate(zip(profiles, frame_ids, strict=True)):
        writer.write(render_sample_frame(robot.camera, frame_id=frame_id, seed=seed + i))
    return Dataset(out)


def missed_by_baseline(labels: ScanLabels, baseline: ScanLabels, margin_m: float = 0.25) -> np.ndarray:
    """(W,) bool: columns where ``labels`` has an obstacle that ``baseline`` misses or puts farther than
    its range + ``margin_m`` (the FN rule of DESIGN.md section 5)."""
    obstacle = labels.state == 1
    with np.errstate(invalid="ignore"):
        farther = ~(baseline.range <= labels.range + margin_m)
    return obstacle & farther


def run_demo(
    out: str | os.PathLike, seed: int = 0, closed_loop_steps: int = 500, *, overwrite: bool = False
) -> list[str]:
    """Write the sample dataset, per-robot labels and pictures under a new folder ``out`` (``overwrite``:
    replace what it holds); return summary lines.

    ``closed_loop_steps`` bounds each robot's drive (500 = the trials' 50 s timeout).
    """
    out = Path(out)
    job = {"seed": seed, "closed_loop_steps": closed_loop_steps}
    claim_output_dir(out, "demo", job, overwrite=overwrite, resumable=False)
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
    lines += ["", *perception_demo(out, out / "synth")]
    lines += ["", *closed_loop_demo(out / "closed_loop", seed=seed, max_steps=closed_loop_steps)]
    return lines


def closed_loop_demo(out: Path, seed: int = 0, max_steps: int = 500) -> list[str]:
    """One route per built-in robot through one held-out scene, driven by the built-in models."""
    from dataclasses import asdict

    from agninav.evaluate.benchmark import planner_config
    from agninav.evaluate.closed_loop import TrialConfig, run_trial
    from agninav.evaluate.gallery import GalleryPanel, plot_gallery
    from agninav.evaluate.record import TrialRecorder
    from agninav.evaluate.routes import held_out_scene, plan_route
    from agninav.evaluate.sensing import NetworkScan
    from agninav.perception.predict import I2SPredictor
    from agninav.planner.dclp import DclpPlanner, default_policy_path
    from agninav.sim.collision import CollisionWorld
    from agninav.sim.render import SceneRenderer

    profiles = [load_robot(name) for name in BUILTIN_ROBOTS]
    for index in range(50):  # the first held-out scene with a route for every robot
        scene = held_out_scene(index, seed)
        world = CollisionWorld(scene)
        routes = [
            plan_route(scene, world, p.embodiment, np.random.default_rng([seed, index, i]), index)
            for i, p in enumerate(profiles)
        ]
        if all(routes):
            break
    predictor = I2SPredictor.load("default", threads=1)
    config = TrialConfig(max_steps=max_steps)
    lines = [
        f"Closed loop in held-out scene {scene.scene_id} (I2S {predictor.config.preset} + DRL-DCLP, built-in):",
        "",
        "| robot | route (m) | outcome | steps | bag |",
        "|---|---|---|---|---|",
    ]
    panels = []
    with SceneRenderer(*config.image_size, shadow_size=1024) as renderer:
        for profile, route in zip(profiles, routes, strict=True):
            planner_cfg = planner_config(profile, config)
            planner = DclpPlanner.load(default_policy_path(planner_cfg.fov_deg), planner_cfg)
            source = NetworkScan(predictor, rectify=profile.rectify_with_imu)
            bag = out / "bags" / profile.name
            with TrialRecorder(bag) as recorder:
                result = run_trial(
                    profile,
                    route,
                    scene,
                    renderer,
                    source,
                    planner,
                    method="agninav",
                    config=config,
                    seed=seed,
                    on_step=recorder,
                )
            panels.append(GalleryPanel(f"{profile.name}: {result.outcome}", scene, profile, [asdict(result)]))
            lines.append(f"| {profile.name} | {route.length_m:.1f} | {result.outcome} | {result.steps} | {bag} |")
    gallery = out / "gallery.png"
    plot_gallery(gallery, panels, ["agninav"], f"{scene.scene_id}: one route per robot (footprint every 1 s)")
    return [*lines, "", f"Trajectory gallery: {gallery}"]


def perception_demo(out: Path, synthetic: Path) -> list[str]:
    """The built-in I2S model on the synthetic demo frames (scenes it never saw): per-robot scans, the
    accuracy table and the H_max sweep picture."""
    from agninav.perception.evaluate import evaluate, plot_sweep
    from agninav.perception.predict import I2SPredictor

    predictor = I2SPredictor.load("default")
    dataset = Dataset(synthetic)
    frame = dataset.frame(dataset.frame_ids[0])
    lines = [
        f"I2S ({predictor.config.preset}, built-in) on {frame.frame_id} for each robot's H_max:",
        "",
        "| robot | H_max (m) | obstacle bins of 64 | nearest obstacle (m) |",
        "|---|---|---|---|",
    ]
    for name in BUILTIN_ROBOTS:
        h = load_robot(name).embodiment.h_max
        bins = predictor.predict(frame.rgb, h, frame.camera).planner_scan.ranges
        hits = bins < predictor.config.depth_max
        lines.append(f"| {name} | {h:.2f} | {int(hits.sum())} | {bins.min():.2f} |")
    report = evaluate(predictor, synthetic, split=None, heights=(0.42, 0.60, 0.95), pair=(0.42, 0.95), progress=False)
    plot_sweep(out / "pictures" / "i2s_sweep.png", predictor, synthetic, split=None)
    return [
        *lines,
        "",
        f"I2S accuracy on the {report.frames} synthetic demo frames:",
        "",
        report.table(),
        f"H_max sweep picture: {out / 'pictures' / 'i2s_sweep.png'}",
    ]


def synthetic_demo(out: Path, seed: int = 0) -> list[str]:
    """A 4-scene synthetic dataset with its statistics table and contact sheet."""
    from agninav.data.stats import dataset_stats
    from agninav.sim.synth import SynthConfig, synthesize
    from agninav.viz import contact_sheet

    # 168x126: the built-in I2S model's input size and the built-in cameras' aspect ratio.
    synthesize(
        SynthConfig(out=str(out), scenes=4, frames_per_scene=3, seed=seed, width=168, height=126), progress=False
    )
    synthetic = Dataset(out)
    contact_sheet(out / "contact_sheet.png", [synthetic.frame(f) for f in synthetic.frame_ids[::2]])
    return [
        f"Synthetic dataset {out} ({len(synthetic)} frames), contact sheet {out / 'contact_sheet.png'}:",
        "",
        dataset_stats(synthetic, progress=False).table(),
    ]
