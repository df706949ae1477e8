"""Typed configurations: embodiment c_e, kinematic limits, camera, robot profiles; YAML load and save.

All lengths are metres, angles radians, times seconds. Frames follow REP-103 (see ``docs/conventions.md``):
the robot base frame has x forward, y left, z up, origin on the floor under the footprint centre; the camera
optical frame has x right, y down, z forward.

Every dataclass validates itself on construction and raises :class:`~agninav.errors.ConfigError` naming the
field and the value. :func:`load_yaml` adds the file name and the YAML path of the field.
"""

from __future__ import annotations

import dataclasses
import math
import os
import types
import typing
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import yaml

from agninav.atomic import atomic_write_bytes
from agninav.errors import ConfigError, InputError

H_MAX_LIMIT_M = 3.0
"""Largest collision-relevant height AgniNav accepts (metres); the paper's robots span 0.42-0.95 m."""


def _require(ok: bool, field_name: str, value: object, requirement: str) -> None:
    if not ok:
        raise ConfigError(f"{field_name} = {value!r}: {requirement}")


def _finite(value: float) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


@dataclass(frozen=True)
class Embodiment:
    """Collision-relevant embodiment configuration c_e = (H_max, L1, L2, W/2) (paper section III-A).

    The footprint rectangle in the base frame is x in [-l2, l1], y in [-half_width, half_width]; the
    protected vertical band is h in [0, h_max] above the floor.
    """

    h_max: float
    """H_max: top of the rigid collision envelope above the floor, metres, in (0, 3]."""
    l1: float
    """L1: forward extent of the footprint from the base origin, metres, > 0."""
    l2: float
    """L2: rear extent of the footprint from the base origin, metres, > 0."""
    half_width: float
    """W/2: half of the footprint width, metres, > 0."""

    def __post_init__(self) -> None:
        _require(
            _finite(self.h_max) and 0.0 < self.h_max <= H_MAX_LIMIT_M,
            "h_max",
            self.h_max,
            f"must be in (0, {H_MAX_LIMIT_M}] m",
        )
        for name in ("l1", "l2", "half_width"):
            value = getattr(self, name)
            _require(_finite(value) and value > 0.0, name, value, "must be a positive length in metres")

    @property
    def perimeter(self) -> float:
        """Footprint perimeter 2 (L1 + L2) + 4 (W/2), metres (the planner groups robots by it)."""
        return 2.0 * (self.l1 + self.l2) + 4.0 * self.half_width

    def footprint_corners(self) -> np.ndarray:
        """Footprint corners in the base frame, (4, 2) float64 metres, counter-clockwise from front-left."""
        return np.array(
            [
                [self.l1, self.half_width],
                [-self.l2, self.half_width],
                [-self.l2, -self.half_width],
                [self.l1, -self.half_width],
            ]
        )


@dataclass(frozen=True)
class KinematicLimits:
    """Platform kinematic limits kappa_e = (v_max, w_max, a_max, alpha_max)."""

    v_max: float
    """Largest forward speed, m/s, > 0."""
    w_max: float
    """Largest yaw rate magnitude, rad/s, > 0."""
    a_max: float
    """Largest linear acceleration magnitude, m/s^2, > 0."""
    alpha_max: float
    """Largest yaw acceleration magnitude, rad/s^2, > 0."""

    def __post_init__(self) -> None:
        for name in ("v_max", "w_max", "a_max", "alpha_max"):
            value = getattr(self, name)
            _require(_finite(value) and value > 0.0, name, value, "must be positive and finite")


@dataclass(frozen=True)
class PinholeCamera:
    """Distortion-free pinhole intrinsics.

    Pixel (u, v) = (column, row) with pixel centres at integer coordinates: the image spans
    u in [-0.5, width - 0.5]. A centred principal point is therefore ((width-1)/2, (height-1)/2).
    """

    width: int
    """Image width, pixels, > 0."""
    height: int
    """Image height, pixels, > 0."""
    fx: float
    """Horizontal focal length, pixels, > 0."""
    fy: float
    """Vertical focal length, pixels, > 0."""
    cx: float
    """Principal point column, pixels, inside the image: [-0.5, width - 0.5]."""
    cy: float
    """Principal point row, pixels, inside the image: [-0.5, height - 0.5]."""

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            _require(
                isinstance(value, int) and not isinstance(value, bool) and value > 0,
                name,
                value,
                "must be a positive integer number of pixels",
            )
        for name in ("fx", "fy"):
            value = getattr(self, name)
            _require(_finite(value) and value > 0.0, name, value, "focal length must be positive (pixels)")
        _require(
            _finite(self.cx) and -0.5 <= self.cx <= self.width - 0.5,
            "cx",
            self.cx,
            f"principal point must lie inside the image of width {self.width} ([-0.5, {self.width - 0.5}])",
        )
        _require(
            _finite(self.cy) and -0.5 <= self.cy <= self.height - 0.5,
            "cy",
            self.cy,
            f"principal point must lie inside the image of height {self.height} ([-0.5, {self.height - 0.5}])",
        )

    @classmethod
    def from_matrix(cls, k: np.ndarray | list, width: int, height: int) -> PinholeCamera:
        """Build from a 3x3 matrix K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] and the image size.

        Raises:
            ConfigError: if K is not 3x3, has skew, or a last row other than (0, 0, 1).
        """
        k = np.asarray(k, dtype=np.float64)
        _require(k.shape == (3, 3), "K", k.shape, "must be a 3x3 matrix")
        _require(k[0, 1] == 0 and k[1, 0] == 0, "K", k.tolist(), "must have no skew (K[0,1] = K[1,0] = 0)")
        _require(np.allclose(k[2], [0, 0, 1]), "K", k.tolist(), "last row must be (0, 0, 1)")
        return cls(int(width), int(height), float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]))

    @classmethod
    def from_hfov(cls, width: int, height: int, hfov_rad: float) -> PinholeCamera:
        """Square pixels, centred principal point, and the given horizontal field of view (radians)."""
        _require(0.0 < hfov_rad < math.pi, "hfov_rad", hfov_rad, "must be in (0, pi)")
        f = (width / 2.0) / math.tan(hfov_rad / 2.0)
        return cls(width, height, f, f, (width - 1) / 2.0, (height - 1) / 2.0)

    @property
    def matrix(self) -> np.ndarray:
        """K, (3, 3) float64."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def hfov(self) -> float:
        """Horizontal field of view between the outer pixel edges, radians."""
        return math.atan((self.cx + 0.5) / self.fx) + math.atan((self.width - 0.5 - self.cx) / self.fx)

    @property
    def vfov(self) -> float:
        """Vertical field of view between the outer pixel edges, radians."""
        return math.atan((self.cy + 0.5) / self.fy) + math.atan((self.height - 0.5 - self.cy) / self.fy)

    def resized(self, width: int, height: int) -> PinholeCamera:
        """Intrinsics of the image resized to (width, height) pixels (pixel-centre convention kept)."""
        sx, sy = width / self.width, height / self.height
        return PinholeCamera(
            width, height, self.fx * sx, self.fy * sy, (self.cx + 0.5) * sx - 0.5, (self.cy + 0.5) * sy - 0.5
        )

    def cropped(self, u0: int, v0: int, width: int, height: int) -> PinholeCamera:
        """Intrinsics of the crop whose top-left pixel is (u0, v0) of this image, size (width, height)."""
        _require(
            u0 >= 0 and v0 >= 0 and u0 + width <= self.width and v0 + height <= self.height,
            "crop",
            (u0, v0, width, height),
            f"must lie inside the {self.width}x{self.height} image",
        )
        return PinholeCamera(width, height, self.fx, self.fy, self.cx - u0, self.cy - v0)

    def check_image(self, shape: tuple[int, ...], what: str) -> None:
        """Raise InputError unless an array of this ``shape`` (H, W, ...) fits the calibrated size."""
        if len(shape) < 2 or shape[0] != self.height or shape[1] != self.width:
            raise InputError(
                f"{what} has shape {tuple(shape)}, but the camera is {self.width}x{self.height} "
                f"(expected ({self.height}, {self.width}, ...))"
            )


@dataclass(frozen=True)
class CameraMount:
    """Where the camera sits on the robot: position in the base frame and attitude relative to level.

    Attitude is relative to level, as REP-103 Euler angles of the camera body (x forward, y left, z up):
    positive ``pitch`` tilts the optical axis down, positive ``roll`` lifts the camera's left side.
    """

    z_cam: float
    """Height of the optical centre above the floor, metres, > 0."""
    x_cam: float = 0.0
    """Forward offset of the optical centre from the base origin, metres."""
    pitch: float = 0.0
    """Pitch of the optical axis below the horizon, radians, |pitch| < pi/2."""
    roll: float = 0.0
    """Roll about the optical axis, radians, |roll| < pi/2."""

    def __post_init__(self) -> None:
        _require(_finite(self.z_cam) and self.z_cam > 0.0, "z_cam", self.z_cam, "must be > 0 m")
        _require(_finite(self.x_cam), "x_cam", self.x_cam, "must be finite (metres)")
        for name in ("pitch", "roll"):
            value = getattr(self, name)
            _require(_finite(value) and abs(value) < math.pi / 2, name, value, "must be in (-pi/2, pi/2) rad")

    @property
    def is_level(self) -> bool:
        """True when pitch and roll are both zero (the nominal training frame)."""
        return self.pitch == 0.0 and self.roll == 0.0

    def levelled(self) -> CameraMount:
        """The same mount with zero pitch and roll (the nominal, rectified frame)."""
        return dataclasses.replace(self, pitch=0.0, roll=0.0)


@dataclass(frozen=True)
class CalibratedCamera:
    """A camera with intrinsics and mounting: enough to turn a pixel and a depth into a height."""

    intrinsics: PinholeCamera
    mount: CameraMount

    def levelled(self) -> CalibratedCamera:
        """The same camera in the nominal level frame (zero pitch and roll)."""
        return CalibratedCamera(self.intrinsics, self.mount.levelled())


@dataclass(frozen=True)
class RobotProfile:
    """Everything AgniNav needs to know about one robot."""

    name: str
    """Short identifier, e.g. ``dmr4``."""
    platform: str
    """Platform type (diff-drive, quadruped, humanoid, ...), informational."""
    embodiment: Embodiment
    kinematics: KinematicLimits
    camera: CalibratedCamera
    camera_model: str = ""
    """Camera product name, informational."""
    rectify_with_imu: bool = False
    """Rectify each image with the IMU roll/pitch before perception (legged robots)."""
    description: str = ""
    """Free text: where the numbers come from."""
    notes: dict[str, str] = field(default_factory=dict)
    """Provenance of individual values (field path -> explanation)."""

    def __post_init__(self) -> None:
        _require(bool(self.name) and self.name.strip() == self.name, "name", self.name, "must be non-empty")


# ---------------------------------------------------------------------------------------------------------
# YAML

T = TypeVar("T")


def from_dict(cls: type[T], data: Any, path: str = "") -> T:
    """Build dataclass ``cls`` from plain YAML data, strictly.

    Unknown keys, missing required keys, wrong types and invalid values raise ConfigError naming the
    dotted field path. Written here rather than with a generic library so that every error carries the
    YAML path of the field, including errors raised by the dataclasses' own validation.
    """
    where = path or cls.__name__
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    known = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; allowed: {sorted(known)}")
    kwargs = {}
    for name, f in known.items():
        key_path = f"{path}.{name}" if path else name
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"{key_path}: missing required key")
            continue
        kwargs[name] = _convert(hints[name], data[name], key_path)
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        raise ConfigError(f"{path + '.' if path else ''}{exc}") from None


def _convert(tp: Any, value: Any, path: str) -> Any:
    if dataclasses.is_dataclass(tp):
        return from_dict(tp, value, path)
    origin = typing.get_origin(tp)
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{path} = {value!r}: expected a mapping")
        return {str(k): str(v) for k, v in value.items()}
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{path} = {value!r}: expected a list")
        item = typing.get_args(tp)[0]
        return tuple(_convert(item, v, f"{path}[{i}]") for i, v in enumerate(value))
    if origin in (typing.Union, types.UnionType):
        raise ConfigError(f"{path}: union types are not supported in configs")
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{path} = {value!r}: expected true or false")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{path} = {value!r}: expected an integer")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{path} = {value!r}: expected a number")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path} = {value!r}: expected a string")
        return value
    raise ConfigError(f"{path}: unsupported config type {tp!r}")


def to_dict(obj: Any) -> dict[str, Any]:
    """Plain-data form of a config dataclass (the inverse of :func:`from_dict`)."""
    return dataclasses.asdict(obj)


def load_yaml(cls: type[T], path: str | os.PathLike) -> T:
    """Load dataclass ``cls`` from a YAML file.

    Raises:
        ConfigError: naming the file and the field when the file is missing, not YAML, or invalid.
    """
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML ({exc})") from None
    try:
        return from_dict(cls, data)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def save_yaml(obj: Any, path: str | os.PathLike) -> None:
    """Write a config dataclass to YAML atomically (temporary file, then rename)."""
    text = yaml.safe_dump(to_dict(obj), sort_keys=False, allow_unicode=True)
    atomic_write_bytes(path, text.encode())


# ---------------------------------------------------------------------------------------------------------
# Built-in robot profiles

BUILTIN_ROBOTS = ("dmr1", "dmr2", "dmr3", "dmr4", "dmr5")
"""The five robots of the paper's Table "Collision-Relevant Embodiment Configurations"."""


def builtin_robot_path(name: str) -> Path:
    """Path of a built-in profile YAML shipped inside the package."""
    return Path(str(resources.files("agninav") / "robots" / f"{name}.yaml"))


def load_robot(name_or_path: str | os.PathLike) -> RobotProfile:
    """Load a built-in profile by name (``dmr1``..``dmr5``) or a profile YAML file by path.

    Raises:
        ConfigError: for an unknown name, a missing file or invalid contents.
    """
    text = str(name_or_path)
    if text in BUILTIN_ROBOTS:
        return load_yaml(RobotProfile, builtin_robot_path(text))
    path = Path(text)
    if path.suffix in (".yaml", ".yml") or path.exists():
        return load_yaml(RobotProfile, path)
    raise ConfigError(f"robot {text!r}: not a built-in profile {list(BUILTIN_ROBOTS)} and not a YAML file")
