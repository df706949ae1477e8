"""Procedural indoor scenes from a seed: rooms, corridors, offices, labs and junctions.

Each layout builds walls with door openings, then places furniture of the three hazard classes:
overhanging (table and desk tops on thin legs at 0.45-0.85 m, wall shelves with open space beneath,
hanging signs and lamps, horizontal bars and railings, counters whose top overhangs their base),
low-lying (cables, door thresholds, low boxes and steps 2-15 cm high) and ordinary (cabinets, boxes,
poles, chairs, pillars, people-sized cylinders). Appearance (textures, colours, lights) is randomised
from the same seed. ``generate_scene(seed, layout)`` is deterministic.

A new layout is one function ``(rng, builder) -> None`` registered in :data:`LAYOUTS`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from agninav.errors import ConfigError
from agninav.sim.scene import FLOOR_TEXTURES, WALL_TEXTURES, Appearance, Light, Primitive, Scene

WALL_THICKNESS = 0.1


def _colour(rng: np.random.Generator, lo: float = 0.15, hi: float = 0.9) -> tuple[float, float, float]:
    return tuple(float(c) for c in rng.uniform(lo, hi, 3))


@dataclass
class _Builder:
    """Collects primitives and the 2D boxes they occupy, for rejection sampling of free places."""

    rng: np.random.Generator
    bounds: tuple[float, float, float, float]
    ceiling: float
    primitives: list[Primitive] = field(default_factory=list)
    occupied: list[tuple[float, float, float, float]] = field(default_factory=list)
    wall_texture: str = "plaster"
    wall_rgb: tuple[float, float, float] = (0.8, 0.8, 0.8)

    def add(
        self,
        name: str,
        shape: str,
        semantic: str,
        hazard: str,
        x: float,
        y: float,
        z_min: float,
        size: tuple[float, float, float],
        yaw: float = 0.0,
        rgb=None,
        texture: str = "",
    ) -> None:
        rgb = rgb if rgb is not None else _colour(self.rng)
        self.primitives.append(
            Primitive(
                f"{name}_{len(self.primitives)}",
                shape,
                semantic,
                hazard,
                float(x),
                float(y),
                float(z_min),
                tuple(float(s) for s in size),
                float(yaw),
                rgb,
                texture,
            )
        )

    def wall(self, x0: float, y0: float, x1: float, y1: float, doors: int = 0) -> None:
        """A straight wall from (x0, y0) to (x1, y1) with ``doors`` openings (lintel above each)."""
        length = math.hypot(x1 - x0, y1 - y0)
        yaw = math.atan2(y1 - y0, x1 - x0)
        cuts: list[tuple[float, float]] = []
        for _ in range(doors):
            width = self.rng.uniform(0.9, 1.3)
            if length < width + 1.0:
                break
            start = self.rng.uniform(0.4, length - width - 0.4)
            if all(start > b + 0.3 or start + width < a - 0.3 for a, b in cuts):
                cuts.append((start, start + width))
        edges = [0.0] + [v for c in sorted(cuts) for v in c] + [length]
        ux, uy = (x1 - x0) / length, (y1 - y0) / length
        for a, b in zip(edges[0::2], edges[1::2], strict=True):
            if b - a > 0.05:
                mid = (a + b) / 2
                self.add(
                    "wall",
                    "box",
                    "wall",
                    "ordinary",
                    x0 + ux * mid,
                    y0 + uy * mid,
                    0.0,
                    (b - a, WALL_THICKNESS, self.ceiling),
                    yaw,
                    self.wall_rgb,
                    self.wall_texture,
                )
        for a, b in cuts:
            mid = (a + b) / 2
            cx, cy = x0 + ux * mid, y0 + uy * mid
            lintel = self.rng.uniform(2.0, 2.2)
            self.add(
                "lintel",
                "box",
                "door_lintel",
                "overhanging",
                cx,
                cy,
                lintel,
                (b - a, WALL_THICKNESS, self.ceiling - lintel),
                yaw,
                self.wall_rgb,
            )
            if self.rng.random() < 0.5:  # a door threshold, 2-4 cm high
                self.add(
                    "threshold",
                    "box",
                    "threshold",
                    "low-lying",
                    cx,
                    cy,
                    0.0,
                    (b - a, 0.12, self.rng.uniform(0.02, 0.04)),
                    yaw,
                )

    def room(self, x0: float, y0: float, x1: float, y1: float, doors: int) -> None:
        """Four walls around [x0, x1] x [y0, y1]; the doors go in random walls."""
        per_wall = np.bincount(self.rng.integers(0, 4, doors), minlength=4)
        self.wall(x0, y0, x1, y0, per_wall[0])
        self.wall(x1, y0, x1, y1, per_wall[1])
        self.wall(x1, y1, x0, y1, per_wall[2])
        self.wall(x0, y1, x0, y0, per_wall[3])

    def free_spot(self, half_x: float, half_y: float, margin: float = 0.35, tries: int = 40):
        """A free (x, y, yaw) inside the bounds for an object of the given half extents, or None."""
        bx0, by0, bx1, by1 = self.bounds
        for _ in range(tries):
            yaw = float(self.rng.choice([0.0, math.pi / 2, self.rng.uniform(0, math.pi)]))
            c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
            ex, ey = half_x * c + half_y * s, half_x * s + half_y * c
            if bx1 - bx0 < 2 * (ex + 0.2) or by1 - by0 < 2 * (ey + 0.2):
                return None
            x = self.rng.uniform(bx0 + ex + 0.15, bx1 - ex - 0.15)
            y = self.rng.uniform(by0 + ey + 0.15, by1 - ey - 0.15)
            box = (x - ex - margin, y - ey - margin, x + ex + margin, y + ey + margin)
            if all(box[2] < o[0] or box[0] > o[2] or box[3] < o[1] or box[1] > o[3] for o in self.occupied):
                self.occupied.append((x - ex, y - ey, x + ex, y + ey))
                return x, y, yaw
        return None


def _local(x: float, y: float, yaw: float, dx: float, dy: float) -> tuple[float, float]:
    c, s = math.cos(yaw), math.sin(yaw)
    return x + c * dx - s * dy, y + s * dx + c * dy


# --- furniture -------------------------------------------------------------------------------------------


def table(b: _Builder, semantic: str = "table") -> None:
    """A table or desk: a top at 0.45-0.85 m on four thin legs (box or round)."""
    length, width = b.rng.uniform(0.6, 1.8), b.rng.uniform(0.5, 0.9)
    spot = b.free_spot(length / 2, width / 2)
    if spot is None:
        return
    x, y, yaw = spot
    top_z, thick = b.rng.uniform(0.45, 0.85), b.rng.uniform(0.025, 0.05)
    colour, leg = _colour(b.rng), b.rng.uniform(0.02, 0.05)
    b.add(
        f"{semantic}_top",
        "box",
        f"{semantic}_top",
        "overhanging",
        x,
        y,
        top_z - thick,
        (length, width, thick),
        yaw,
        colour,
    )
    round_legs = b.rng.random() < 0.5
    inset = b.rng.uniform(0.03, 0.12)
    for sx in (-1, 1):
        for sy in (-1, 1):
            lx, ly = _local(x, y, yaw, sx * (length / 2 - inset), sy * (width / 2 - inset))
            if round_legs:
                b.add(
                    f"{semantic}_leg",
                    "cylinder",
                    f"{semantic}_leg",
                    "ordinary",
                    lx,
                    ly,
                    0.0,
                    (leg / 2, leg / 2, top_z - thick),
                    0.0,
                    colour,
                )
            else:
                b.add(
                    f"{semantic}_leg",
                    "box",
                    f"{semantic}_leg",
                    "ordinary",
                    lx,
                    ly,
                    0.0,
                    (leg, leg, top_z - thick),
                    yaw,
                    colour,
                )


def chair(b: _Builder) -> None:
    """A chair: four legs, a seat at ~0.45 m (overhanging) and a backrest."""
    spot = b.free_spot(0.23, 0.23, margin=0.2)
    if spot is None:
        return
    x, y, yaw = spot
    seat, colour = b.rng.uniform(0.42, 0.5), _colour(b.rng)
    b.add("chair_seat", "box", "chair_seat", "overhanging", x, y, seat - 0.04, (0.45, 0.45, 0.04), yaw, colour)
    for sx in (-1, 1):
        for sy in (-1, 1):
            lx, ly = _local(x, y, yaw, sx * 0.2, sy * 0.2)
            b.add(
                "chair_leg", "cylinder", "chair_leg", "ordinary", lx, ly, 0.0, (0.015, 0.015, seat - 0.04), 0.0, colour
            )
    bx, by = _local(x, y, yaw, -0.21, 0.0)
    b.add("chair_back", "box", "chair_back", "overhanging", bx, by, seat, (0.03, 0.45, 0.4), yaw, colour)


def shelf(b: _Builder) -> None:
    """A shelf with open space beneath: boards at 0.35-1.2 m between two side panels."""
    length, depth = b.rng.uniform(0.6, 1.6), b.rng.uniform(0.25, 0.45)
    spot = b.free_spot(length / 2, depth / 2)
    if spot is None:
        return
    x, y, yaw = spot
    colour, height = _colour(b.rng), b.rng.uniform(1.2, 1.9)
    lowest = b.rng.uniform(0.35, 0.7)
    for z in np.arange(lowest, height - 0.1, b.rng.uniform(0.3, 0.45)):
        b.add("shelf_board", "box", "shelf", "overhanging", x, y, z, (length, depth, 0.03), yaw, colour)
    for s in (-1, 1):
        px, py = _local(x, y, yaw, s * length / 2, 0.0)
        b.add("shelf_side", "box", "shelf_side", "ordinary", px, py, 0.0, (0.03, depth, height), yaw, colour)


def hanging(b: _Builder) -> None:
    """A hanging sign or lamp at 0.5-1.3 m above the floor, on a rod from the ceiling."""
    spot = b.free_spot(0.4, 0.2, margin=0.1)
    if spot is None:
        return
    x, y, yaw = spot
    bottom = b.rng.uniform(0.5, 1.3)
    if b.rng.random() < 0.5:
        size = (b.rng.uniform(0.4, 0.9), b.rng.uniform(0.02, 0.05), b.rng.uniform(0.15, 0.4))
        b.add("sign", "box", "hanging_sign", "overhanging", x, y, bottom, size, yaw)
        top = bottom + size[2]
    else:
        radius = b.rng.uniform(0.1, 0.25)
        b.add("lamp", "cylinder", "hanging_lamp", "overhanging", x, y, bottom, (radius, radius, 0.15), 0.0)
        top = bottom + 0.15
    b.add(
        "rod",
        "cylinder",
        "hanging_rod",
        "overhanging",
        x,
        y,
        top,
        (0.008, 0.008, max(0.05, b.ceiling - top)),
        0.0,
        (0.2, 0.2, 0.2),
    )


def railing(b: _Builder) -> None:
    """A horizontal bar at 0.35-1.0 m between two posts."""
    length = b.rng.uniform(0.8, 2.5)
    spot = b.free_spot(length / 2, 0.05)
    if spot is None:
        return
    x, y, yaw = spot
    height, colour = b.rng.uniform(0.35, 1.0), _colour(b.rng)
    b.add("bar", "box", "railing_bar", "overhanging", x, y, height, (length, 0.04, 0.04), yaw, colour)
    for s in (-1, 1):
        px, py = _local(x, y, yaw, s * length / 2, 0.0)
        b.add("post", "cylinder", "railing_post", "ordinary", px, py, 0.0, (0.025, 0.025, height + 0.04), 0.0, colour)


def counter(b: _Builder) -> None:
    """A counter whose top (0.85-1.0 m) overhangs its base by 0.15-0.35 m."""
    length, depth = b.rng.uniform(1.0, 2.5), b.rng.uniform(0.4, 0.6)
    over = b.rng.uniform(0.15, 0.35)
    spot = b.free_spot(length / 2, (depth + over) / 2)
    if spot is None:
        return
    x, y, yaw = spot
    top_z, colour = b.rng.uniform(0.85, 1.0), _colour(b.rng)
    bx, by = _local(x, y, yaw, 0.0, -over / 2)
    b.add("counter_base", "box", "counter_base", "ordinary", bx, by, 0.0, (length, depth, top_z - 0.04), yaw, colour)
    b.add("counter_top", "box", "counter_top", "overhanging", x, y, top_z - 0.04, (length, depth + over, 0.04), yaw)


def low_obstacle(b: _Builder) -> None:
    """A cable, a low box or a step, 2-15 cm high."""
    kind = b.rng.choice(["cable", "low_box", "step"])
    if kind == "cable":
        length = b.rng.uniform(1.0, 3.0)
        spot = b.free_spot(length / 2, 0.02, margin=0.1)
        if spot:
            b.add(
                "cable",
                "box",
                "cable",
                "low-lying",
                *spot[:2],
                0.0,
                (length, 0.025, b.rng.uniform(0.02, 0.03)),
                spot[2],
                _colour(b.rng, 0.05, 0.4),
            )
        return
    length, width = b.rng.uniform(0.25, 0.8), b.rng.uniform(0.25, 0.8)
    spot = b.free_spot(length / 2, width / 2, margin=0.2)
    if spot:
        height = b.rng.uniform(0.05, 0.15) if kind == "low_box" else b.rng.uniform(0.1, 0.15)
        b.add(kind, "box", kind, "low-lying", *spot[:2], 0.0, (length, width, height), spot[2])


def ordinary_obstacle(b: _Builder) -> None:
    """A cabinet, box, pole, pillar or person-sized cylinder."""
    kind = b.rng.choice(["cabinet", "box", "pole", "pillar", "person"])
    if kind in ("cabinet", "box"):
        length, width = b.rng.uniform(0.3, 1.2), b.rng.uniform(0.3, 0.7)
        height = b.rng.uniform(0.8, 2.0) if kind == "cabinet" else b.rng.uniform(0.2, 0.7)
        spot = b.free_spot(length / 2, width / 2)
        if spot:
            b.add(kind, "box", kind, "ordinary", *spot[:2], 0.0, (length, width, height), spot[2])
        return
    radius = {
        "pole": b.rng.uniform(0.02, 0.06),
        "pillar": b.rng.uniform(0.15, 0.3),
        "person": b.rng.uniform(0.18, 0.25),
    }
    height = b.ceiling if kind in ("pole", "pillar") else b.rng.uniform(1.5, 1.9)
    spot = b.free_spot(radius[kind], radius[kind], margin=0.25)
    if spot:
        b.add(kind, "cylinder", kind, "ordinary", *spot[:2], 0.0, (radius[kind], radius[kind], height), 0.0)


FURNITURE: dict[str, Callable[[_Builder], None]] = {
    "table": table,
    "chair": chair,
    "shelf": shelf,
    "hanging": hanging,
    "railing": railing,
    "counter": counter,
    "low": low_obstacle,
    "ordinary": ordinary_obstacle,
}


def _furnish(b: _Builder, counts: dict[str, tuple[int, int]]) -> None:
    for kind, (lo, hi) in counts.items():
        for _ in range(int(b.rng.integers(lo, hi + 1))):
            FURNITURE[kind](b)


# --- layouts ---------------------------------------------------------------------------------------------


def _room_layout(b: _Builder, counts: dict[str, tuple[int, int]]) -> None:
    x0, y0, x1, y1 = b.bounds
    b.room(x0, y0, x1, y1, doors=int(b.rng.integers(1, 3)))
    _furnish(b, counts)


def layout_room(b: _Builder) -> None:
    """A room with a mix of everything."""
    _room_layout(
        b,
        {
            "table": (1, 2),
            "chair": (0, 2),
            "shelf": (0, 1),
            "hanging": (0, 2),
            "railing": (0, 1),
            "counter": (0, 1),
            "low": (1, 3),
            "ordinary": (1, 4),
        },
    )


def layout_office(b: _Builder) -> None:
    """Desks and chairs, cabinets, cables on the floor."""
    _room_layout(
        b, {"table": (2, 4), "chair": (2, 4), "shelf": (0, 1), "hanging": (0, 1), "low": (1, 3), "ordinary": (1, 3)}
    )


def layout_lab(b: _Builder) -> None:
    """Benches, shelves, counters, railings and low clutter."""
    _room_layout(
        b,
        {
            "table": (2, 3),
            "shelf": (1, 2),
            "counter": (0, 1),
            "railing": (0, 2),
            "hanging": (0, 2),
            "low": (2, 4),
            "ordinary": (1, 3),
        },
    )


def layout_corridor(b: _Builder) -> None:
    """A long narrow corridor with doors, signs and clutter along it."""
    x0, y0, x1, y1 = b.bounds
    b.room(x0, y0, x1, y1, doors=int(b.rng.integers(1, 4)))
    _furnish(b, {"hanging": (1, 3), "railing": (0, 1), "low": (1, 3), "ordinary": (1, 3), "table": (0, 1)})


def layout_junction(b: _Builder) -> None:
    """Two corridors crossing (a + or T junction) inside a hall, with clutter."""
    x0, y0, x1, y1 = b.bounds
    b.room(x0, y0, x1, y1, doors=1)
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    half = b.rng.uniform(0.8, 1.3)
    # Four corner blocks leave a cross of corridors between them; a T drops one arm.
    for sx in (-1, 1):
        for sy in (-1, 1):
            bx0, bx1 = sorted((cx + sx * half, x1 if sx > 0 else x0))
            by0, by1 = sorted((cy + sy * half, y1 if sy > 0 else y0))
            b.add(
                "block",
                "box",
                "wall",
                "ordinary",
                (bx0 + bx1) / 2,
                (by0 + by1) / 2,
                0.0,
                (bx1 - bx0, by1 - by0, b.ceiling),
                0.0,
                b.wall_rgb,
                b.wall_texture,
            )
            b.occupied.append((bx0, by0, bx1, by1))
    if b.rng.random() < 0.5:
        b.add(
            "block",
            "box",
            "wall",
            "ordinary",
            cx,
            y1 - (y1 - cy - half) / 2,
            0.0,
            (2 * half + 0.2, y1 - cy - half, b.ceiling),
            0.0,
            b.wall_rgb,
            b.wall_texture,
        )
        b.occupied.append((cx - half, cy + half, cx + half, y1))
    _furnish(b, {"hanging": (1, 2), "low": (1, 3), "ordinary": (1, 2), "railing": (0, 1)})


LAYOUTS: dict[str, tuple[Callable[[_Builder], None], tuple[float, float], tuple[float, float]]] = {
    "room": (layout_room, (4.0, 8.0), (3.5, 7.0)),
    "office": (layout_office, (5.0, 9.0), (4.0, 7.0)),
    "lab": (layout_lab, (5.0, 10.0), (4.0, 8.0)),
    "corridor": (layout_corridor, (8.0, 15.0), (1.6, 2.6)),
    "junction": (layout_junction, (7.0, 10.0), (7.0, 10.0)),
}
"""Layout name -> (builder, x extent range, y extent range in metres)."""


def _appearance(rng: np.random.Generator, motion_blur: bool) -> Appearance:
    lights = []
    for i in range(int(rng.integers(1, 4))):
        direction = (float(rng.uniform(-0.6, 0.6)), float(rng.uniform(-0.6, 0.6)), -1.0)
        warm = rng.uniform(0.85, 1.0)
        strength = rng.uniform(0.4, 0.8) if i == 0 else rng.uniform(0.1, 0.35)
        rgb = (strength, strength * warm, strength * warm * rng.uniform(0.85, 1.0))
        lights.append(Light(direction, tuple(float(c) for c in rgb), cast_shadow=i == 0))
    return Appearance(
        floor_texture=str(rng.choice(FLOOR_TEXTURES)),
        floor_rgb=_colour(rng, 0.25, 0.85),
        floor_texture_scale_m=float(rng.uniform(0.3, 1.2)),
        lights=tuple(lights),
        ambient=float(rng.uniform(0.35, 0.55)),
        exposure_noise=float(rng.uniform(0.0, 0.08)),
        motion_blur_px=float(rng.uniform(0.0, 6.0)) if motion_blur and rng.random() < 0.3 else 0.0,
    )


def generate_scene(seed: int, layout: str = "room", *, scene_id: str | None = None, motion_blur: bool = False) -> Scene:
    """A reproducible procedural scene.

    Args:
        seed: the scene's seed; the same seed and layout give the same scene.
        layout: one of :data:`LAYOUTS`.
        scene_id: name in datasets (default ``<layout>-<seed>``).
        motion_blur: allow a random horizontal motion blur in the appearance.

    Raises:
        ConfigError: for an unknown layout name.
    """
    if layout not in LAYOUTS:
        raise ConfigError(f"layout = {layout!r}: must be one of {sorted(LAYOUTS)}")
    rng = np.random.default_rng([seed, sorted(LAYOUTS).index(layout)])
    build, (lx0, lx1), (ly0, ly1) = LAYOUTS[layout]
    size_x, size_y = rng.uniform(lx0, lx1), rng.uniform(ly0, ly1)
    bounds = (0.0, -size_y / 2, size_x, size_y / 2)
    ceiling = float(rng.uniform(2.4, 3.0))
    builder = _Builder(
        rng, bounds, ceiling, wall_texture=str(rng.choice(WALL_TEXTURES)), wall_rgb=_colour(rng, 0.55, 0.95)
    )
    build(builder)
    # An outer hall behind the doors and a ceiling over everything, so every ray ends on a surface.
    margin = 3.0
    hall = (bounds[0] - margin, bounds[1] - margin, bounds[2] + margin, bounds[3] + margin)
    builder.bounds = hall
    builder.room(*hall, doors=0)
    width, depth = hall[2] - hall[0], hall[3] - hall[1]
    builder.add(
        "ceiling",
        "box",
        "ceiling",
        "overhanging",
        (hall[0] + hall[2]) / 2,
        (hall[1] + hall[3]) / 2,
        ceiling,
        (width + 0.2, depth + 0.2, 0.1),
        0.0,
        (0.9, 0.9, 0.88),
    )
    return Scene(
        scene_id=scene_id or f"{layout}-{seed}",
        layout=layout,
        seed=seed,
        bounds=tuple(float(v) for v in bounds),
        ceiling_height=ceiling,
        primitives=tuple(builder.primitives),
        appearance=_appearance(rng, motion_blur),
    )
