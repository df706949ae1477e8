"""Procedural scenes and their 2.5D collision world."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agninav.config import Embodiment
from agninav.errors import ConfigError
from agninav.sim.collision import CollisionWorld, Pose2D
from agninav.sim.generate import LAYOUTS, generate_scene
from agninav.sim.scene import HAZARD_CLASSES, Primitive, Scene


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_scenes_are_reproducible_and_serialisable(layout, tmp_path):
    a, b = generate_scene(3, layout), generate_scene(3, layout)
    assert a.to_json() == b.to_json()
    assert generate_scene(4, layout).to_json() != a.to_json()
    a.save(tmp_path / "scene.json")
    assert Scene.load(tmp_path / "scene.json") == a


def test_layouts_contain_every_hazard_class():
    seen = {layout: set() for layout in LAYOUTS}
    for layout in LAYOUTS:
        for seed in range(6):
            seen[layout] |= {p.hazard for p in generate_scene(seed, layout).primitives}
    for layout, hazards in seen.items():
        assert hazards == set(HAZARD_CLASSES), layout
    tops = [p for s in range(10) for p in generate_scene(s, "office").primitives if p.semantic == "table_top"]
    assert tops and all(0.45 <= p.z_max <= 0.85 for p in tops)
    lows = [p for s in range(10) for p in generate_scene(s, "lab").primitives if p.hazard == "low-lying"]
    assert lows and all(0.02 <= p.size[2] <= 0.15 for p in lows)


def test_bad_names_are_clear_errors(tmp_path):
    with pytest.raises(ConfigError, match="layout = 'castle'"):
        generate_scene(0, "castle")
    with pytest.raises(ConfigError, match="hazard = 'spiky'"):
        Primitive("p", "box", "box", "spiky", 0, 0, 0, (1, 1, 1))
    with pytest.raises(ConfigError, match="texture = 'marble'"):
        Primitive("p", "box", "wall", "ordinary", 0, 0, 0, (1, 1, 1), texture="marble")
    (tmp_path / "bad.json").write_text('{"version": 1, "scene_id": 3}')
    with pytest.raises(ConfigError, match="bad.json"):
        Scene.load(tmp_path / "bad.json")


def _scene(*prims: Primitive) -> Scene:
    return Scene("t", "room", 0, (0.0, -3.0, 6.0, 3.0), 2.5, prims)


def _table() -> tuple[Primitive, ...]:
    top = Primitive("top", "box", "table_top", "overhanging", 2.0, 0.0, 0.70, (1.2, 0.8, 0.04))
    legs = tuple(
        Primitive(f"leg{i}", "cylinder", "table_leg", "ordinary", 2.0 + sx * 0.55, sy * 0.35, 0.0, (0.02, 0.02, 0.70))
        for i, (sx, sy) in enumerate(((-1, -1), (-1, 1), (1, -1), (1, 1)))
    )
    return (top, *legs)


def test_collisions_count_only_obstacles_in_the_band():
    world = CollisionWorld(_scene(*_table()))
    short = Embodiment(h_max=0.42, l1=0.2, l2=0.2, half_width=0.15)
    tall = Embodiment(h_max=0.95, l1=0.2, l2=0.2, half_width=0.15)
    under_the_table = Pose2D(2.0, 0.0, 0.0)
    assert not world.collides(under_the_table, short)  # passes under the 0.70 m top, between the legs
    assert world.collides(under_the_table, tall)
    assert world.colliding(under_the_table, tall) == [0]
    on_a_leg = Pose2D(2.55, 0.35, 0.3)
    assert world.collides(on_a_leg, short)
    assert not world.collides(Pose2D(4.5, 0.0, 1.0), tall)
    # The footprint's orientation matters: a long robot turned sideways reaches the leg.
    long = Embodiment(h_max=0.42, l1=0.7, l2=0.7, half_width=0.1)
    assert not world.collides(Pose2D(2.0, 0.0, 0.0), long)
    assert world.collides(Pose2D(2.0, 0.0, math.atan2(0.35, 0.55)), long)


def test_ray_cast_distances_and_height_bands():
    wall = Primitive("wall", "box", "wall", "ordinary", 5.05, 0.0, 0.0, (0.1, 6.0, 2.5))
    pole = Primitive("pole", "cylinder", "pole", "ordinary", 3.0, 1.0, 0.0, (0.1, 0.1, 2.0))
    tilted = Primitive("crate", "box", "box", "ordinary", 0.0, -2.5, 0.0, (0.6, 0.6, 0.5), yaw=math.pi / 4)
    world = CollisionWorld(_scene(wall, pole, *_table(), tilted))
    # Straight ahead at 0-0.42 m the legs are off the ray: the wall at 5 m.
    ranges, hit = world.ray_cast((0.0, 0.0), np.array([0.0]), (0.0, 0.42))
    assert ranges[0] == pytest.approx(5.0) and world.names[hit[0]] == "wall"
    ranges, hit = world.ray_cast((0.0, 0.0), np.array([0.0]), (0.0, 0.95))
    assert ranges[0] == pytest.approx(1.4) and world.names[hit[0]] == "top"
    angle = math.atan2(1.0, 3.0)
    ranges, _ = world.ray_cast((0.0, 0.0), np.array([angle]), (0.0, 1.0))
    assert ranges[0] == pytest.approx(math.hypot(3.0, 1.0) - 0.1, abs=1e-9)
    ranges, _ = world.ray_cast((0.0, 0.0), np.array([-math.pi / 2]), (0.0, 1.0))
    assert ranges[0] == pytest.approx(2.5 - 0.3 * math.sqrt(2), abs=1e-9)  # the crate's corner faces us
    ranges, hit = world.ray_cast((0.0, 0.0), np.array([math.pi]), (0.0, 1.0), max_range=10.0)
    assert ranges[0] == np.inf and hit[0] == -1
