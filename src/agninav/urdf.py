"""c_e and the camera mounting from a URDF (the paper's stated future work): ``agninav robot from-urdf``.

The robot stands in its default joint configuration (every joint at 0, or the values given). Every
collision primitive of every link (box, cylinder, sphere, mesh) is placed in the base link's frame
(REP-103: x forward, y left, z up) with the URDF's own kinematics (``yourdfpy``); meshes are loaded with
``trimesh``. Then, with the floor at the lowest collision point (the robot stands on it):

- H_max = highest collision point above the floor;
- L1 = farthest point ahead of the base origin, L2 = farthest behind, W/2 = farthest to either side;
- z_cam = camera link origin above the floor, x_cam = its forward offset, pitch and roll of its optical
  axis (the link's x axis, REP-103 body convention, or its z axis for an ``*optical*`` frame, REP-103's
  optical convention).

An optional margin is added to H_max, L1, L2 and W/2. A cylinder's circle is sampled as a polygon
circumscribing it, so the extents are never smaller than the true ones. Every number is reported with
the link and primitive that set it (:attr:`UrdfEmbodiment.provenance`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from agninav.config import CalibratedCamera, CameraMount, Embodiment, RobotProfile, load_robot
from agninav.errors import InputError

_CIRCLE_POINTS = 32


@dataclass(frozen=True)
class UrdfEmbodiment:
    """What a URDF says about a robot: c_e, the camera mounting and where each number came from."""

    embodiment: Embodiment
    mount: CameraMount
    provenance: dict[str, str] = field(default_factory=dict)
    """Field -> how it was obtained (link, primitive, value before the margin)."""


def _load(path: Path):
    import yourdfpy

    if not path.is_file():
        raise InputError(f"{path}: no such URDF file")
    try:
        return yourdfpy.URDF.load(
            str(path), build_scene_graph=True, load_meshes=False, build_collision_scene_graph=False
        )
    except Exception as exc:  # yourdfpy and lxml raise many types for a broken file
        raise InputError(f"{path}: not a readable URDF ({type(exc).__name__}: {exc})") from None


def _mesh_points(urdf_path: Path, filename: str, scale) -> np.ndarray:
    import trimesh

    for prefix in ("package://", "file://"):
        if filename.startswith(prefix):
            filename = filename[len(prefix) :]
            break
    candidates = [Path(filename), urdf_path.parent / filename]
    # package://pkg/meshes/x.stl: also look beside the URDF without the package name
    candidates += [urdf_path.parent / Path(*Path(filename).parts[1:])] if len(Path(filename).parts) > 1 else []
    found = next((c for c in candidates if c.is_file()), None)
    if found is None:
        raise InputError(f"{urdf_path}: mesh {filename!r} not found (looked in {[str(c) for c in candidates]})")
    try:
        mesh = trimesh.load(found, force="mesh")
    except Exception as exc:  # trimesh raises many types for unreadable meshes
        raise InputError(f"{found}: cannot read the mesh ({exc})") from None
    factor = np.ones(3) if scale is None else np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,))
    return np.asarray(mesh.vertices, dtype=np.float64) * factor


def _primitive_points(geometry, urdf_path: Path) -> tuple[str, np.ndarray]:
    """(description, points in the collision's own frame) of a primitive; its extremes are the primitive's."""
    if geometry.box is not None:
        half = np.asarray(geometry.box.size, dtype=np.float64) / 2
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], np.float64)
        return f"box {np.round(2 * half, 3).tolist()}", corners * half
    if geometry.cylinder is not None:
        r, length = geometry.cylinder.radius, geometry.cylinder.length
        a = np.linspace(0, 2 * math.pi, _CIRCLE_POINTS, endpoint=False)
        ring = r / math.cos(math.pi / _CIRCLE_POINTS) * np.stack([np.cos(a), np.sin(a)], 1)
        points = np.concatenate([np.c_[ring, np.full(len(a), z)] for z in (-length / 2, length / 2)])
        return f"cylinder r={r:g} l={length:g}", points
    if geometry.sphere is not None:
        r = geometry.sphere.radius
        # the axis-aligned extremes of a sphere are its centre +- r along each axis, in any orientation
        return f"sphere r={r:g}", np.concatenate([np.eye(3) * r, -np.eye(3) * r])
    if geometry.mesh is not None:
        return f"mesh {geometry.mesh.filename}", _mesh_points(urdf_path, geometry.mesh.filename, geometry.mesh.scale)
    raise InputError(f"{urdf_path}: a collision element has no geometry")


def embodiment_from_urdf(
    path: str | os.PathLike,
    base_link: str,
    camera_link: str,
    *,
    margin_m: float = 0.0,
    joints: dict[str, float] | None = None,
) -> UrdfEmbodiment:
    """Compute c_e and the camera mounting of the URDF at ``path`` (see the module docstring).

    Raises:
        InputError: an unreadable URDF, a link or joint it does not have, no collision geometry, or a mesh
            that cannot be found or read.
    """
    path = Path(path)
    if not (math.isfinite(margin_m) and margin_m >= 0):
        raise InputError(f"margin = {margin_m}: must be >= 0 m")
    urdf = _load(path)
    links = {link.name: link for link in urdf.robot.links}
    for name, what in ((base_link, "base link"), (camera_link, "camera link")):
        if name not in links:
            raise InputError(f"{path}: no {what} {name!r}; links: {sorted(links)}")
    if joints:
        unknown = sorted(set(joints) - set(urdf.actuated_joint_names))
        if unknown:
            raise InputError(f"{path}: no movable joints {unknown}; movable: {urdf.actuated_joint_names}")
        urdf.update_cfg(joints)
    points, owners = [], []
    for link in urdf.robot.links:
        to_base = np.asarray(urdf.get_transform(link.name, base_link), dtype=np.float64)
        for collision in link.collisions:
            what, local = _primitive_points(collision.geometry, path)
            origin = np.eye(4) if collision.origin is None else np.asarray(collision.origin, dtype=np.float64)
            t = to_base @ origin
            points.append(local @ t[:3, :3].T + t[:3, 3])
            owners += [f"link {link.name!r} {what}"] * len(local)
    if not points:
        raise InputError(f"{path}: no link has collision geometry")
    p = np.concatenate(points)
    lo, hi = p.min(0), p.max(0)
    i_floor, i_top = int(p[:, 2].argmin()), int(p[:, 2].argmax())
    i_front, i_back = int(p[:, 0].argmax()), int(p[:, 0].argmin())
    i_side = int(np.abs(p[:, 1]).argmax())
    floor = float(lo[2])
    h_max, l1, l2, half_width = float(hi[2] - floor), float(hi[0]), float(-lo[0]), float(np.abs(p[:, 1]).max())
    if l1 <= 0 or l2 <= 0:
        raise InputError(
            f"{path}: the collision geometry does not surround the origin of {base_link!r} (x from {lo[0]:.3f} to "
            f"{hi[0]:.3f} m); the footprint rectangle x in [-L2, L1] needs it inside"
        )
    cam = np.asarray(urdf.get_transform(camera_link, base_link), dtype=np.float64)
    optical = "optical" in camera_link
    forward = cam[:3, 2] if optical else cam[:3, 0]
    left = -cam[:3, 0] if optical else cam[:3, 1]
    up = np.cross(forward, left)
    yaw = math.degrees(math.atan2(float(forward[1]), float(forward[0])))
    if abs(yaw) > 2.0:
        raise InputError(
            f"{path}: the optical axis of {camera_link!r} points {yaw:.1f} deg to the side of {base_link!r}'s x axis; "
            "AgniNav's camera looks forward (use the camera's body frame, x forward, or its optical frame)"
        )
    pitch = -math.asin(float(np.clip(forward[2], -1, 1)))
    roll = math.atan2(float(left[2]), float(up[2]))
    m = margin_m
    suffix = f" + margin {m:g} m" if m else ""
    provenance = {
        "floor": f"lowest collision point, {owners[i_floor]}, z = {floor:.3f} m in {base_link!r}",
        "h_max": f"top of {owners[i_top]} at z = {hi[2]:.3f} m, {h_max:.3f} m above the floor{suffix}",
        "l1": f"front of {owners[i_front]} at x = {l1:.3f} m{suffix}",
        "l2": f"back of {owners[i_back]} at x = {-l2:.3f} m{suffix}",
        "half_width": f"side of {owners[i_side]} at |y| = {half_width:.3f} m{suffix}",
        "z_cam": f"origin of {camera_link!r} at z = {cam[2, 3]:.3f} m, {cam[2, 3] - floor:.3f} m above the floor",
        "x_cam": f"origin of {camera_link!r} at x = {cam[0, 3]:.3f} m",
        "pitch": f"optical axis ({'z' if optical else 'x'} axis of {camera_link!r}) "
        f"{math.degrees(pitch):.1f} deg below the horizon",
    }
    return UrdfEmbodiment(
        Embodiment(h_max=h_max + m, l1=l1 + m, l2=l2 + m, half_width=half_width + m),
        CameraMount(z_cam=float(cam[2, 3] - floor), x_cam=float(cam[0, 3]), pitch=pitch, roll=roll),
        provenance,
    )


def profile_from_urdf(result: UrdfEmbodiment, name: str, like: str = "dmr1", source: str = "") -> RobotProfile:
    """A robot profile with the URDF's c_e and camera mounting; kinematic limits and intrinsics (which a URDF
    does not hold) come from the profile ``like``, and the profile's notes say so."""
    template = load_robot(like)
    notes = {f"embodiment.{k}": v for k, v in result.provenance.items() if k in ("h_max", "l1", "l2", "half_width")}
    notes.update({f"camera.mount.{k}": v for k, v in result.provenance.items() if k in ("z_cam", "x_cam", "pitch")})
    notes["floor"] = result.provenance["floor"]
    notes["kinematics"] = f"copied from {template.name}: a URDF has no base velocity limits; set your robot's"
    notes["camera.intrinsics"] = f"copied from {template.name}: replace with your calibration"
    return RobotProfile(
        name=name,
        platform=template.platform,
        embodiment=result.embodiment,
        kinematics=template.kinematics,
        camera=CalibratedCamera(template.camera.intrinsics, result.mount),
        camera_model=template.camera_model,
        rectify_with_imu=template.rectify_with_imu,
        description=f"From URDF {source}" if source else "From a URDF",
        notes=notes,
    )
