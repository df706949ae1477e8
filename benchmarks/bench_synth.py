"""Synthetic-data speed on one core: render (RGB + depth + segmentation) and write, per frame.

    .venv/bin/python benchmarks/bench_synth.py [--frames 60] [--repeats 3]

Prints a markdown table (mean +- std over repeats) at 224x224 and 640x480. One process, so the figures
are per core; ``agninav synth`` runs one such process per core. The baseline in the same run is the
exact numba ray caster of the built-in sample room (depth and mask only, no RGB shading, no GL).
"""

from __future__ import annotations

import argparse
import math
import statistics
import subprocess
import tempfile
import time

import numpy as np

from agninav.config import CalibratedCamera, CameraMount, PinholeCamera
from agninav.data.format import DatasetWriter, Frame
from agninav.data.sample import ray_cast
from agninav.sim.collision import CollisionWorld
from agninav.sim.generate import generate_scene
from agninav.sim.render import SceneRenderer
from agninav.sim.synth import sample_pose


def measure(width: int, height: int, frames: int, out: str) -> dict[str, float]:
    """Frames per second of render only, render + write, and the ray-casting baseline."""
    intrinsics = PinholeCamera.from_hfov(width, height, math.radians(80))
    scenes = [generate_scene(s, layout) for s, layout in enumerate(("room", "office", "lab", "corridor"))]
    writer = DatasetWriter(out)
    rates = {}
    with SceneRenderer(width, height) as renderer:
        for write in (False, True):
            n, start = 0, time.perf_counter()
            for i in range(frames):
                scene = scenes[i // max(1, frames // len(scenes)) % len(scenes)]
                if renderer.scene is not scene:
                    renderer.set_scene(scene)
                    world = CollisionWorld(scene)
                rng = np.random.default_rng(i)
                z_cam = (0.42, 0.6, 0.9)[i % 3]
                camera = CalibratedCamera(intrinsics, CameraMount(z_cam=z_cam))
                view = renderer.render(camera, sample_pose(scene, world, z_cam, rng), rng)
                if write:
                    writer.write(
                        Frame(f"f{i:04d}", view.rgb, view.depth, view.ground_mask, camera, segment=view.segment)
                    )
                n += 1
            rates["render + write" if write else "render"] = n / (time.perf_counter() - start)
    camera = CalibratedCamera(intrinsics, CameraMount(z_cam=0.6))
    ray_cast(camera)
    start = time.perf_counter()
    for _ in range(frames):
        ray_cast(camera)
    rates["baseline: exact ray cast (depth + mask)"] = frames / (time.perf_counter() - start)
    return rates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=60, help="frames per measurement (default 60)")
    parser.add_argument("--repeats", type=int, default=3, help="repeats (default 3)")
    args = parser.parse_args()
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    print(f"one process, {args.frames} frames x {args.repeats} repeats, commit {commit or 'unknown'}\n")
    print("| size | measurement | frames/s | ms/frame |\n|---|---|---|---|")
    for width, height in ((224, 224), (640, 480)):
        runs = []
        for _ in range(args.repeats):
            with tempfile.TemporaryDirectory() as out:
                runs.append(measure(width, height, args.frames, out))
        for name in runs[0]:
            values = [r[name] for r in runs]
            mean, std = statistics.mean(values), statistics.pstdev(values)
            print(f"| {width}x{height} | {name} | {mean:.1f} +- {std:.1f} | {1e3 / mean:.1f} |")


if __name__ == "__main__":
    main()
