"""Camera poses of a recording -> this project's camera attitude and height above the floor.

A recording's poses are camera-to-world transforms T_world_optical (4 x 4, metres) of the colour camera's
optical frame (x right, y down, z forward). Their rotation and the world's up axis give the camera's pitch
and roll in this project's convention (REP-103: pitch > 0 looks down, roll > 0 lifts the left side). With
R_base_optical = attitude_matrix(pitch, roll) @ OPTICAL_TO_BASE, the up vector seen in the optical frame is

    u = R_world_optical^T up_world = (-sin r cos p, -cos r cos p, -sin p),

so pitch = asin(-u_z) and roll = atan2(-u_x, -u_y).

The world origin is arbitrary, so a pose alone does not say how high the camera is: the floor does. Each
frame that shows the floor gives "elevation minus fitted height" (elevation = up . t_world), an estimate of
the floor's level in the world; :func:`floor_level` takes their median and rejects the outliers, and every
frame's height is then its elevation minus that level (frames that do not show the floor included).

Readers: TUM RGB-D ``groundtruth.txt`` (``timestamp tx ty tz qx qy qz qw``, ``#`` comments) and 4 x 4
matrices in text files (ScanNet ``pose/N.txt``, 7-Scenes ``frame-N.pose.txt``).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agninav.errors import ConfigError, DatasetError

UP_AXES = {
    "+x": (1.0, 0.0, 0.0),
    "-x": (-1.0, 0.0, 0.0),
    "+y": (0.0, 1.0, 0.0),
    "-y": (0.0, -1.0, 0.0),
    "+z": (0.0, 0.0, 1.0),
    "-z": (0.0, 0.0, -1.0),
}
"""World up axes by name. TUM's motion-capture frame and ScanNet's reconstructions are z-up (``+z``)."""


def up_vector(name: str) -> np.ndarray:
    """The unit up vector of the world frame named ``+x`` ... ``-z``, (3,) float64.

    Raises:
        ConfigError: an unknown name.
    """
    try:
        return np.array(UP_AXES[name])
    except KeyError:
        raise ConfigError(f"up axis = {name!r}: choose one of {sorted(UP_AXES)}") from None


def quaternion_matrix(qx: float, qy: float, qz: float, qw: float) -> np.ndarray:
    """Rotation matrix (3, 3) of a quaternion (x, y, z, w); it is normalised first (TUM rounds to 4 digits)."""
    q = np.array([qx, qy, qz, qw], dtype=np.float64)
    x, y, z, w = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def attitude_from_rotation(r_world_optical: np.ndarray, up_world: np.ndarray) -> tuple[float, float]:
    """Pitch and roll (radians, REP-103) of a camera whose optical frame has rotation ``r_world_optical``.

    Args:
        r_world_optical: (3, 3) rotation taking optical-frame coordinates to world coordinates.
        up_world: the world's up direction (3,), any length.

    Returns:
        (pitch, roll): pitch > 0 looks down, roll > 0 lifts the camera's left side.
    """
    u = np.asarray(r_world_optical, dtype=np.float64).T @ np.asarray(up_world, dtype=np.float64)
    u = u / np.linalg.norm(u)
    pitch = math.asin(max(-1.0, min(1.0, -u[2])))
    roll = math.atan2(-u[0], -u[1])
    return pitch, roll


def read_tum_trajectory(path: str | Path) -> tuple[list[float], np.ndarray]:
    """A TUM RGB-D trajectory file (``groundtruth.txt``): sorted timestamps and (N, 4, 4) camera-to-world poses.

    A pose with a non-finite number is kept as NaN (the frames nearest to it are skipped and counted).

    Raises:
        DatasetError: a line that is not ``timestamp tx ty tz qx qy qz qw``, naming file and line.
    """
    path = Path(path)
    stamps, poses = [], []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        parts = line.split()
        try:
            if len(parts) != 8:
                raise ValueError
            t, tx, ty, tz, qx, qy, qz, qw = (float(p) for p in parts)
        except ValueError:
            raise DatasetError(f"{path}:{number}: expected 'timestamp tx ty tz qx qy qz qw', got {line!r}") from None
        pose = np.full((4, 4), np.nan)
        if all(math.isfinite(v) for v in (tx, ty, tz, qx, qy, qz, qw)) and (qx, qy, qz, qw) != (0, 0, 0, 0):
            pose = np.eye(4)
            pose[:3, :3] = quaternion_matrix(qx, qy, qz, qw)
            pose[:3, 3] = (tx, ty, tz)
        stamps.append(t)
        poses.append(pose)
    order = np.argsort(stamps, kind="stable")
    return [stamps[i] for i in order], np.array([poses[i] for i in order]).reshape(-1, 4, 4)


def read_matrix(path: str | Path) -> np.ndarray:
    """A 4 x 4 matrix in a text file: camera-to-world poses (ScanNet ``pose/N.txt``, 7-Scenes ``frame-N.pose.txt``)
    and ScanNet's intrinsics (``intrinsic/intrinsic_depth.txt``).

    Non-finite entries are returned as they are (ScanNet writes ``-inf`` where tracking was lost).

    Raises:
        DatasetError: a file that is not four rows of four numbers, naming file and line.
    """
    path = Path(path)
    rows = [line for line in path.read_text().splitlines() if line.strip()]
    if len(rows) != 4:
        raise DatasetError(f"{path}: expected a 4 x 4 matrix (4 rows of 4 numbers), got {len(rows)} rows")
    matrix = np.empty((4, 4))
    for number, line in enumerate(rows, 1):
        try:
            values = [float(v) for v in line.split()]
            if len(values) != 4:
                raise ValueError
        except ValueError:
            raise DatasetError(f"{path}:{number}: expected 4 numbers, got {line!r}") from None
        matrix[number - 1] = values
    return matrix


def pose_is_finite(pose: np.ndarray) -> bool:
    """True when every entry of the pose is finite (lost tracking writes NaN or inf)."""
    return bool(np.isfinite(pose).all())


def _slerp(q0: np.ndarray, q1: np.ndarray, s: float) -> np.ndarray:
    dot = float(q0 @ q1)
    if dot < 0:  # the shorter way round
        q1, dot = -q1, -dot
    if dot > 0.9995:
        q = q0 + s * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = math.acos(dot)
    return (math.sin((1 - s) * theta) * q0 + math.sin(s * theta) * q1) / math.sin(theta)


def _matrix_quaternion(r: np.ndarray) -> np.ndarray:
    """(x, y, z, w) of a rotation matrix (Shepperd's method, stable for every rotation)."""
    trace = np.trace(r)
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s]
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
        q = [0.0, 0.0, 0.0, (r[k, j] - r[j, k]) / s]
        q[i] = 0.25 * s
        q[j] = (r[j, i] + r[i, j]) / s
        q[k] = (r[k, i] + r[i, k]) / s
    return np.array(q)


def pose_at(stamps: list[float], poses: np.ndarray, t: float, tolerance_s: float) -> np.ndarray | None:
    """The camera-to-world pose at time ``t``: interpolated between the poses on either side when both lie
    within ``tolerance_s`` (translation linearly, rotation by slerp), else the nearest one within it.

    Returns:
        (4, 4) pose, possibly non-finite (a lost pose nearest in time); None when no pose is near enough.
    """
    i = bisect.bisect_left(stamps, t)
    before = i - 1 if i > 0 else None
    after = i if i < len(stamps) else None
    near = [j for j in (before, after) if j is not None and abs(stamps[j] - t) <= tolerance_s]
    if not near:
        return None
    if len(near) == 2 and stamps[after] > stamps[before]:
        p0, p1 = poses[before], poses[after]
        if not (pose_is_finite(p0) and pose_is_finite(p1)):
            return p0 if not pose_is_finite(p0) else p1
        s = (t - stamps[before]) / (stamps[after] - stamps[before])
        q = _slerp(_matrix_quaternion(p0[:3, :3]), _matrix_quaternion(p1[:3, :3]), s)
        pose = np.eye(4)
        pose[:3, :3] = quaternion_matrix(*q)
        pose[:3, 3] = (1 - s) * p0[:3, 3] + s * p1[:3, 3]
        return pose
    return poses[min(near, key=lambda j: abs(stamps[j] - t))]


@dataclass(frozen=True)
class FloorLevel:
    """The floor's level in a recording's world, from per-frame floor fits."""

    level: float
    """Height of the floor along the up axis in world coordinates, metres (median of the accepted fits)."""
    accepted: frozenset[str]
    """Frames whose fit lies within the tolerance of the level."""
    rejected: frozenset[str]
    """Frames whose fit is an outlier (another horizontal plane, a table top taken for the floor)."""


def floor_level(estimates: dict[str, float], tolerance_m: float = 0.05) -> FloorLevel | None:
    """The floor's world level from per-frame estimates ``elevation - fitted height`` (metres).

    The median of the estimates is the level; estimates farther than ``tolerance_m`` from it are outliers,
    and the level is the median of the others. None when there is no estimate.
    """
    if not estimates:
        return None
    values = np.array(list(estimates.values()))
    first = float(np.median(values))
    accepted = {f for f, e in estimates.items() if abs(e - first) <= tolerance_m}
    level = float(np.median([estimates[f] for f in accepted]))
    return FloorLevel(level, frozenset(accepted), frozenset(set(estimates) - accepted))
