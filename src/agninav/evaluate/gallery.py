"""Top-down trajectory galleries of benchmark trials: per route the scene, each method's path with footprint
outlines, start, goal and collisions."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agninav.atomic import atomic_output
from agninav.config import RobotProfile
from agninav.evaluate.routes import held_out_scene


@dataclass(frozen=True)
class GalleryPanel:
    """One picture of a gallery: a scene, the robot and the trials driven in it."""

    title: str
    scene: object
    profile: RobotProfile
    results: list[dict]


def benchmark_panels(results: list[dict], profile: RobotProfile, seed: int, max_routes: int = 12):
    """One panel per route of one robot (the first ``max_routes``)."""
    routes = sorted({r["index"] for r in results})[:max_routes]
    return [
        GalleryPanel(
            f"route {i} ({(scene := held_out_scene(i, seed)).layout})",
            scene,
            profile,
            [r for r in results if r["index"] == i],
        )
        for i in routes
    ]


def plot_gallery(path: Path, panels: list[GalleryPanel], methods: list[str], title: str) -> None:
    """Top-down trajectories, one panel per (scene, robot), every method in its colour: obstacles reaching below
    the robot's H_max dark, those entirely above it hatched, the first method's footprint every 1 s, S and E,
    collisions as red crosses."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    colours = {m: plt.cm.tab10(i % 10) for i, m in enumerate(methods)}
    handles = [plt.Line2D([], [], color=colours[m], label=m) for m in methods]
    handles += [
        plt.Line2D([], [], color="red", marker="x", ls="", label="collision"),
        Polygon([[0, 0]], color="0.35", label="reaches below H_max"),
        Polygon([[0, 0]], color="0.82", hatch="///", label="entirely above H_max"),
    ]
    cols = min(4, len(panels))
    rows = math.ceil(len(panels) / cols)
    legend_cols = max(1, min(len(handles), int(3.6 * cols / 1.7)))  # entries about 1.7 in wide: all fit the width
    legend_in = 0.2 * math.ceil(len(handles) / legend_cols) + 0.15
    height = 3.2 * rows + 0.45 + legend_in
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, height), squeeze=False)
    for ax, panel in zip(axes.ravel(), panels, strict=False):
        e, scene = panel.profile.embodiment, panel.scene
        corners = e.footprint_corners()
        for p in scene.primitives:
            if p.semantic == "ceiling":
                continue
            blocking = p.z_min <= e.h_max
            ax.add_patch(
                Polygon(_primitive_outline(p), color="0.35" if blocking else "0.82", hatch=None if blocking else "///")
            )
        for r in panel.results:
            pts = np.asarray(r["path"])
            c = colours.get(r["method"], "k")
            ax.plot(pts[:, 0], pts[:, 1], "-", color=c, lw=1.1)
            if r["method"] == methods[0]:
                for x, y, yaw in pts[::10]:
                    ca, sa = math.cos(yaw), math.sin(yaw)
                    ax.add_patch(Polygon(corners @ np.array([[ca, sa], [-sa, ca]]) + (x, y), fill=False, ec=c, lw=0.5))
            if r["outcome"] == "collision":
                ax.plot(pts[-1, 0], pts[-1, 1], "x", color="red", ms=9, mew=2)
        first = panel.results[0]
        ax.plot(*first["start"][:2], "g^", ms=8)
        ax.text(*first["start"][:2], " S", fontsize=8)
        ax.plot(*first["goal"], "r*", ms=10)
        ax.text(*first["goal"], " E", fontsize=8)
        x0, y0, x1, y1 = scene.bounds
        ax.set_xlim(x0 - 0.2, x1 + 0.2)
        ax.set_ylim(y0 - 0.2, y1 + 0.2)
        ax.set_aspect("equal")
        ax.set_title(panel.title, fontsize=8)
        ax.set_xlabel("x (m, world)", fontsize=6)
        ax.set_ylabel("y (m, world)", fontsize=6)
        ax.tick_params(labelsize=6)
    for ax in axes.ravel()[len(panels) :]:
        ax.axis("off")
    fig.legend(handles=handles, loc="lower center", ncol=legend_cols, fontsize=7)
    fig.suptitle(title, fontsize=9, wrap=True)
    fig.tight_layout(rect=(0, legend_in / height, 1, 1 - 0.35 / height))
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)


def _primitive_outline(p) -> np.ndarray:
    if p.shape == "cylinder":
        a = np.linspace(0, 2 * math.pi, 20, endpoint=False)
        return np.stack([p.x + p.size[0] * np.cos(a), p.y + p.size[0] * np.sin(a)], 1)
    hx, hy = p.size[0] / 2, p.size[1] / 2
    c, s = math.cos(p.yaw), math.sin(p.yaw)
    return np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]]) @ np.array([[c, s], [-s, c]]) + (p.x, p.y)
