"""Scene descriptions: primitives with semantic and hazard classes, and their JSON form.

A scene lives in a world frame with z up and the floor at z = 0 (metres, radians). Every primitive is a
box or a vertical cylinder, possibly rotated about z (``yaw``); a slab is a thin box. The same description
drives the MuJoCo renderer (:mod:`agninav.sim.render`) and the 2.5D collision world
(:mod:`agninav.sim.collision`), so what the camera sees and what the robot hits cannot disagree.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

from agninav.atomic import atomic_write_bytes
from agninav.errors import ConfigError

HAZARD_CLASSES = ("overhanging", "low-lying", "ordinary")
"""Hazard classes of the paper's analysis: obstacles with open space beneath, obstacles 2-15 cm high,
and everything else."""
SHAPES = ("box", "cylinder")
FLOOR_TEXTURES = ("tiles", "wood", "carpet", "concrete", "noise")
WALL_TEXTURES = ("plaster", "concrete", "tiles", "noise")
SCENE_FORMAT_VERSION = 1


@dataclass(frozen=True)
class Primitive:
    """One obstacle primitive in the world frame.

    A box spans ``size`` = (length along its x, width along its y, height) centred at (x, y) and rotated by
    ``yaw``; a cylinder has radius ``size[0]`` and height ``size[2]``. Both span z in [z_min, z_min + height].
    """

    name: str
    shape: str
    """``box`` or ``cylinder``."""
    semantic: str
    """What it is (wall, table_top, table_leg, shelf, cable, person, ...)."""
    hazard: str
    """One of :data:`HAZARD_CLASSES`."""
    x: float
    y: float
    z_min: float
    size: tuple[float, float, float]
    yaw: float = 0.0
    rgb: tuple[float, float, float] = (0.6, 0.6, 0.6)
    """Base colour in [0, 1]."""
    texture: str = ""
    """Optional texture name (walls); empty = plain colour."""

    def __post_init__(self) -> None:
        if self.shape not in SHAPES:
            raise ConfigError(f"primitive {self.name!r}: shape = {self.shape!r}: must be one of {SHAPES}")
        if self.hazard not in HAZARD_CLASSES:
            raise ConfigError(f"primitive {self.name!r}: hazard = {self.hazard!r}: must be one of {HAZARD_CLASSES}")
        if not all(math.isfinite(s) and s > 0 for s in self.size):
            raise ConfigError(f"primitive {self.name!r}: size = {self.size!r}: all extents must be > 0 m")
        if not (math.isfinite(self.z_min) and self.z_min >= 0):
            raise ConfigError(f"primitive {self.name!r}: z_min = {self.z_min!r}: must be >= 0 m (floor at 0)")
        if self.texture and self.texture not in WALL_TEXTURES:
            raise ConfigError(f"primitive {self.name!r}: texture = {self.texture!r}: must be one of {WALL_TEXTURES}")

    @property
    def z_max(self) -> float:
        """Top of the primitive above the floor, metres."""
        return self.z_min + self.size[2]


@dataclass(frozen=True)
class Light:
    """A directional light for rendering."""

    direction: tuple[float, float, float]
    rgb: tuple[float, float, float]
    cast_shadow: bool = False


@dataclass(frozen=True)
class Appearance:
    """Domain-randomised look of a scene (not part of its geometry)."""

    floor_texture: str = "tiles"
    floor_rgb: tuple[float, float, float] = (0.6, 0.55, 0.5)
    floor_texture_scale_m: float = 0.5
    """Size of one texture repeat on the floor, metres."""
    lights: tuple[Light, ...] = (Light((0.3, 0.2, -1.0), (0.8, 0.8, 0.8), True),)
    ambient: float = 0.3
    exposure_noise: float = 0.02
    """Standard deviation of the per-frame multiplicative brightness change."""
    motion_blur_px: float = 0.0
    """Length of an optional horizontal motion-blur kernel, pixels (0 = none)."""

    def __post_init__(self) -> None:
        if self.floor_texture not in FLOOR_TEXTURES:
            raise ConfigError(f"floor_texture = {self.floor_texture!r}: must be one of {FLOOR_TEXTURES}")


@dataclass(frozen=True)
class Scene:
    """A procedural indoor scene: layout, primitives, free space to stand in, and appearance."""

    scene_id: str
    layout: str
    seed: int
    bounds: tuple[float, float, float, float]
    """(x_min, y_min, x_max, y_max) of the walkable area, metres."""
    ceiling_height: float
    primitives: tuple[Primitive, ...]
    appearance: Appearance = field(default_factory=Appearance)

    def to_json(self) -> str:
        """The scene as JSON (the format of ``scenes/<scene_id>.json`` in a dataset)."""
        return json.dumps({"version": SCENE_FORMAT_VERSION, **asdict(self)}, indent=1)

    @classmethod
    def from_json(cls, text: str, source: str = "scene") -> Scene:
        """Parse :meth:`to_json` output.

        Raises:
            ConfigError: naming ``source`` when the JSON is malformed or a value is invalid.
        """
        try:
            data = json.loads(text)
            if data.pop("version", None) != SCENE_FORMAT_VERSION:
                raise ConfigError(f"{source}: scene format version must be {SCENE_FORMAT_VERSION}")
            appearance = data.pop("appearance")
            appearance["lights"] = tuple(
                Light(tuple(li["direction"]), tuple(li["rgb"]), li["cast_shadow"]) for li in appearance["lights"]
            )
            for key in ("floor_rgb",):
                appearance[key] = tuple(appearance[key])
            prims = tuple(
                Primitive(**{**p, "size": tuple(p["size"]), "rgb": tuple(p["rgb"])}) for p in data.pop("primitives")
            )
            return cls(
                **{**data, "bounds": tuple(data["bounds"])}, primitives=prims, appearance=Appearance(**appearance)
            )
        except ConfigError as exc:
            raise ConfigError(f"{source}: {exc}") from None
        except (json.JSONDecodeError, KeyError, TypeError) as exc:
            raise ConfigError(f"{source}: not a valid scene description ({exc!r})") from None

    def save(self, path: str | os.PathLike) -> None:
        """Write the JSON atomically."""
        atomic_write_bytes(path, self.to_json().encode())

    @classmethod
    def load(cls, path: str | os.PathLike) -> Scene:
        """Read a scene JSON file."""
        path = Path(path)
        try:
            text = path.read_text()
        except OSError as exc:
            raise ConfigError(f"{path}: cannot read scene ({exc.strerror})") from None
        return cls.from_json(text, str(path))

    def hazard_of(self, index: int) -> str:
        """Hazard class of primitive ``index``."""
        return self.primitives[index].hazard
