"""Pictures a person looks at to trust a label: the scan over the image, and the scan seen from above.

Colours: red = obstacle, green = confirmed free, grey = unknown, blue = the robot footprint.
"""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.ticker import FuncFormatter

from agninav.atomic import atomic_output
from agninav.config import CalibratedCamera, Embodiment
from agninav.geometry import level_view
from agninav.labels import FREE, OBSTACLE, ScanLabels
from agninav.scan import LaserScan, camera_fov

_COLOURS = {"obstacle": "#d62728", "free": "#2ca02c", "unknown": "#7f7f7f", "robot": "#1f77b4"}


def draw_scan_on_image(ax: Axes, rgb: np.ndarray, labels: ScanLabels, camera: CalibratedCamera) -> None:
    """Image with, per column, the row where the obstacle meets the floor (red), the top of the protected
    band at that depth (thin red), and free/unknown columns marked along the bottom edge."""
    k, z_cam = camera.intrinsics, camera.mount.z_cam
    ax.imshow(rgb)
    u = np.arange(labels.width)
    obstacle = labels.state == OBSTACLE
    with np.errstate(divide="ignore", invalid="ignore"):
        v_floor = k.cy + k.fy * z_cam / labels.z
        v_top = k.cy + k.fy * (z_cam - labels.h_max) / labels.z
    floor = np.where(obstacle, np.clip(v_floor, 0, k.height - 1), np.nan)
    ax.plot(u, floor, ".", color=_COLOURS["obstacle"], ms=1.5, label="obstacle (floor contact)")
    if np.isfinite(labels.h_max):
        top = np.where(obstacle, np.clip(v_top, 0, k.height - 1), np.nan)
        ax.plot(u, top, ".", color=_COLOURS["obstacle"], ms=0.6, alpha=0.6, label="band top at obstacle")
    for state, name in ((FREE, "free"), (-1, "unknown")):
        cols = u[labels.state == state]
        ax.plot(cols, np.full(len(cols), k.height - 3), "|", color=_COLOURS[name], ms=6, label=name)
    ax.set_xlim(-0.5, k.width - 0.5)
    ax.set_ylim(k.height - 0.5, -0.5)
    ax.set_axis_off()
    ax.legend(loc="upper right", fontsize=6, markerscale=4)


def draw_top_down(ax: Axes, scan: LaserScan, camera: CalibratedCamera, embodiment: Embodiment | None) -> None:
    """Top-down view in the base frame (forward up, left to the left): scan, field of view, footprint."""
    a = scan.angles
    r = scan.ranges.astype(np.float64)
    far = scan.range_max

    def to_plot(angle, rng):  # base (x forward, y left) -> plot (right, up)
        return -rng * np.sin(angle), rng * np.cos(angle)

    fov_min, fov_max = camera_fov(camera)
    for edge in (fov_min, fov_max):
        ax.plot(*to_plot(np.array([edge, edge]), np.array([0.0, far])), color="k", lw=0.5, alpha=0.4)
    for mask, name in ((r == np.inf, "free"), (np.isnan(r), "unknown")):
        for angle in a[mask]:
            ax.plot(*to_plot(np.array([angle, angle]), np.array([0.0, far])), color=_COLOURS[name], lw=0.3, alpha=0.25)
    finite = np.isfinite(r)
    ax.plot(*to_plot(a[finite], r[finite]), ".", color=_COLOURS["obstacle"], ms=2, label="obstacle")
    blind = np.isfinite(scan.blind_ranges)
    if blind.any():
        ax.plot(*to_plot(a[blind], scan.blind_ranges[blind]), "--", color="k", lw=0.8, label="blind depth")
    if embodiment is not None:
        corners = np.vstack([embodiment.footprint_corners(), embodiment.footprint_corners()[:1]])
        ax.plot(-corners[:, 1], corners[:, 0], color=_COLOURS["robot"], lw=1.5, label="footprint")
    ax.plot(0.0, camera.mount.x_cam, "^", color=_COLOURS["robot"], ms=5)
    ax.set_aspect("equal")
    ax.set_xlim(-far * 0.8, far * 0.8)
    ax.set_ylim(-0.6, far)
    # The plot's x runs to the right, i.e. along -y: the ticks are labelled with y itself (left positive).
    ax.xaxis.set_major_formatter(FuncFormatter(lambda value, _: f"{0.0 - value:g}"))
    ax.set_xlabel("y, left (m)")
    ax.set_ylabel("x forward (m)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=6)


def plot_labels(
    path: str | os.PathLike,
    rgb: np.ndarray,
    labels: ScanLabels,
    scan: LaserScan,
    camera: CalibratedCamera,
    *,
    embodiment: Embodiment | None = None,
    title: str = "",
) -> None:
    """Write a PNG with the scan over the image (left) and from above (right)."""
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.6), gridspec_kw={"width_ratios": [1.35, 1]})
    draw_scan_on_image(left, rgb, labels, camera)
    draw_top_down(right, scan, camera, embodiment)
    counts = {name: int((labels.state == s).sum()) for s, name in ((1, "obstacle"), (0, "free"), (-1, "unknown"))}
    h = f"H_max = {labels.h_max:.2f} m, " if np.isfinite(labels.h_max) else ""
    fig.suptitle(
        f"{title}\n{h}z_cam = {camera.mount.z_cam:.2f} m; columns: " + ", ".join(f"{v} {k}" for k, v in counts.items()),
        fontsize=9,
    )
    fig.tight_layout()
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def contact_sheet(
    path: str | os.PathLike, frames: list, h_values: tuple[float, float] = (0.3, 0.9), *, title: str = ""
) -> None:
    """A grid a person can scan: per frame RGB | depth | mask | labels at two H_max (level frames).

    Args:
        frames: :class:`agninav.data.Frame` objects (tilted frames are levelled onto the canvas of their labels,
            :func:`agninav.geometry.level_view`).
        h_values: the two H_max of the label panels, metres.
    """
    from agninav.data.format import depth_for_labels
    from agninav.labels import column_min

    columns = ("RGB", "depth (0-8 m)", "ground mask", *(f"labels, H_max {h:.2f} m" for h in h_values))
    fig, axes = plt.subplots(len(frames), len(columns), figsize=(3.0 * len(columns), 2.4 * len(frames)), squeeze=False)
    legend = None
    for row, frame in zip(axes, frames, strict=True):
        row[0].imshow(frame.rgb)
        depth = row[1].imshow(np.where(frame.depth > 0, frame.depth, np.nan), cmap="turbo", vmin=0.0, vmax=8.0)
        row[2].imshow(frame.ground_mask, cmap="gray")
        mount = frame.camera.mount
        rgb, level = level_view(frame.rgb, frame.camera)
        for ax, h in zip(row[3:], h_values, strict=True):
            labels = column_min(depth_for_labels(frame), frame.ground_mask, frame.camera, h)
            draw_scan_on_image(ax, rgb, labels, level)
            legend = legend or ax.get_legend_handles_labels()  # one legend for the sheet, below it
            ax.get_legend().remove()
        for ax in row:
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_axis_on()
        row[0].set_ylabel(f"{frame.frame_id}\nz_cam {mount.z_cam:.2f} m", fontsize=7)
    for ax, name in zip(axes[0], columns, strict=True):
        ax.set_title(name, fontsize=9)
    bar = fig.colorbar(depth, cax=axes[-1, 1].inset_axes((0.0, -0.1, 1.0, 0.05)), orientation="horizontal")
    bar.ax.tick_params(labelsize=6)
    bar.set_label("depth (m); white: no measurement", fontsize=6)
    legend_in = 0.8  # the depth colour bar below the last row, then the legend
    height = fig.get_figheight() + legend_in
    fig.set_figheight(height)
    if legend:
        fig.legend(*legend, loc="lower center", ncol=len(legend[1]), fontsize=8)
    fig.suptitle(
        title or "dataset contact sheet (red: obstacle floor contact; green/grey ticks: free/unknown)", fontsize=10
    )
    fig.tight_layout(rect=(0, legend_in / height, 1, 1))
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)


def import_preview(path: str | os.PathLike, frame, h_max: float) -> None:
    """A PNG to check an imported frame: the image with its ground mask (left) and its column-minimum labels at
    ``h_max`` on the level image (right), with the frame's height and floor-fit provenance in the title.

    Args:
        frame: an :class:`agninav.data.Frame` as the importer wrote it.
        h_max: H_max of the labels, metres.
    """
    from agninav.data.format import depth_for_labels
    from agninav.labels import column_min

    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.9))
    overlay = frame.rgb.astype(np.float32)
    overlay[frame.ground_mask] = 0.5 * overlay[frame.ground_mask] + 0.5 * np.array([44.0, 160.0, 44.0])
    left.imshow(overlay.astype(np.uint8))
    left.set_title("ground mask (green)", fontsize=8)
    left.set_axis_off()
    mount = frame.camera.mount
    rgb, level = level_view(frame.rgb, frame.camera)
    labels = column_min(depth_for_labels(frame), frame.ground_mask, frame.camera, h_max)
    draw_scan_on_image(right, rgb, labels, level)
    right.set_title(f"labels, H_max {h_max:.2f} m (level image)", fontsize=8)
    height, attitude, floor = (frame.extra.get(k, "?") for k in ("height_source", "attitude_source", "floor_fit"))
    fig.suptitle(
        f"{frame.frame_id}: z_cam {mount.z_cam:.2f} m ({height}), pitch {np.degrees(mount.pitch):.1f} deg, "
        f"roll {np.degrees(mount.roll):.1f} deg ({attitude}), floor_fit {floor}",
        fontsize=8,
    )
    fig.tight_layout()
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=80, format="png")
    plt.close(fig)
