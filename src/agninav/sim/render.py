"""Offscreen MuJoCo rendering of scenes: RGB, metric z-depth and per-primitive segmentation.

One template model with a fixed number of box and cylinder slots is compiled once per process and one GL
context is kept; a new scene only rewrites the slots' positions, sizes, colours and materials in place
(a new model costs ~0.1 s and a new renderer ~0.3 s, a scene switch here a few milliseconds).

MuJoCo renders a pinhole camera with square pixels and a centred principal point: fy = (H/2)/tan(fovy/2),
fx = fy, c = ((W-1)/2, (H-1)/2), and its depth buffer is z-depth along the optical axis. The renderer
checks that the requested intrinsics are of that form. Without a GPU, MuJoCo uses Mesa's software GL
through EGL (``MUJOCO_GL=egl``, the default set here) or OSMesa (``MUJOCO_GL=osmesa``).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import cv2
import numpy as np

from agninav.config import CalibratedCamera
from agninav.errors import AgniNavError, ConfigError
from agninav.geometry import optical_to_base
from agninav.sim.collision import Pose2D
from agninav.sim.scene import FLOOR_TEXTURES, WALL_TEXTURES, Scene
from agninav.sim.textures import texture_png

os.environ.setdefault("MUJOCO_GL", "egl")

GL_PACKAGES = {"egl": "libegl1 libopengl0 libgl1-mesa-dri", "osmesa": "libosmesa6"}
"""Debian packages each headless MUJOCO_GL back-end needs (glx needs an X display instead)."""
SEGMENT_NONE, SEGMENT_FLOOR = 0, 1
"""Segment image values: 0 nothing, 1 floor, 2 + i primitive i of the scene."""
_HIDDEN_Z = -50.0  # unused slots sit below the floor, which hides them


class RenderError(AgniNavError):
    """MuJoCo or its GL back-end is missing or failed."""


def _import_mujoco():
    backend = os.environ.get("MUJOCO_GL", "egl")
    try:
        import mujoco
    except ImportError as exc:
        raise RenderError(
            f"cannot import mujoco with MUJOCO_GL={backend} ({exc}). Install the simulation extra "
            f"(pip install 'agninav[sim]') and the Debian packages {GL_PACKAGES.get(backend, GL_PACKAGES['egl'])} "
            "(`make env` installs them)."
        ) from None
    return mujoco


@dataclass(frozen=True)
class RenderedFrame:
    """One rendered view."""

    rgb: np.ndarray
    """(H, W, 3) uint8."""
    depth: np.ndarray
    """(H, W) float32 z-depth, metres; 0 where nothing was hit."""
    segment: np.ndarray
    """(H, W) uint16: 0 nothing, 1 floor, 2 + i primitive i."""

    @property
    def ground_mask(self) -> np.ndarray:
        """(H, W) bool: the floor."""
        return self.segment == SEGMENT_FLOOR


def _template_xml(width: int, height: int, n_box: int, n_cyl: int, n_light: int, shadow_size: int) -> str:
    materials = "\n".join(
        f'<texture name="tex_{kind}_{t}" type="2d" file="{t}.png"/>'
        f'<material name="{kind}_{t}" texture="tex_{kind}_{t}" texuniform="true" texrepeat="2 2"/>'
        for kind, names in (("floor", FLOOR_TEXTURES), ("wall", WALL_TEXTURES))
        for t in names
    )
    boxes = "\n".join(
        f'<geom name="box{i}" type="box" size=".001 .001 .001" pos="0 0 {_HIDDEN_Z}"/>' for i in range(n_box)
    )
    cyls = "\n".join(
        f'<geom name="cyl{i}" type="cylinder" size=".001 .001" pos="0 0 {_HIDDEN_Z}"/>' for i in range(n_cyl)
    )
    lights = "\n".join(
        f'<light name="light{i}" directional="true" dir="0 0 -1" pos="0 0 6" castshadow="{str(i == 0).lower()}"/>'
        for i in range(n_light)
    )
    return f"""
<mujoco model="agninav-scene">
  <statistic extent="30" center="0 0 1"/>
  <visual>
    <global offwidth="{max(width, 640)}" offheight="{max(height, 480)}"/>
    <quality shadowsize="{shadow_size}" numslices="16" numstacks="2" numquads="1"/>
    <map znear="0.0005" zfar="3" shadowclip="0.5"/>
    <headlight ambient="0.3 0.3 0.3" diffuse="0.1 0.1 0.1" specular="0 0 0"/>
  </visual>
  <asset>{materials}</asset>
  <worldbody>
    <geom name="floor" type="plane" size="20 20 5" material="floor_tiles"/>
    {boxes}
    {cyls}
    {lights}
    <camera name="cam" pos="0 0 1" fovy="60"/>
  </worldbody>
</mujoco>"""


class SceneRenderer:
    """Renders scenes with one MuJoCo model and GL context; create one per process and reuse it.

    Args:
        width, height: image size, pixels.
        max_boxes, max_cylinders: slots of the template model; a scene may use at most these.
        shadow_size: shadow-map size (512-1024: shadows are ground-contact cues, 2048 costs 4-7x).
        texture_seed: seed of the procedural texture bank.
    """

    def __init__(
        self,
        width: int,
        height: int,
        *,
        max_boxes: int = 160,
        max_cylinders: int = 64,
        shadow_size: int = 1024,
        texture_seed: int = 0,
    ) -> None:
        mujoco = _import_mujoco()
        self._mj = mujoco
        self.width, self.height = width, height
        assets = {f"{t}.png": texture_png(t, texture_seed) for t in {*FLOOR_TEXTURES, *WALL_TEXTURES}}
        xml = _template_xml(width, height, max_boxes, max_cylinders, 3, shadow_size)
        self.model = mujoco.MjModel.from_xml_string(xml, assets)
        self.data = mujoco.MjData(self.model)
        try:
            self._view = _OffscreenView(mujoco, self.model, width, height)
        except Exception as exc:  # GL failures surface as several exception types
            backend = os.environ.get("MUJOCO_GL", "egl")
            raise RenderError(
                f"MuJoCo could not create an OpenGL context with MUJOCO_GL={backend} ({exc}). Install the "
                f"Debian packages {GL_PACKAGES.get(backend, GL_PACKAGES['egl'])} (`make env` does), or try "
                "MUJOCO_GL=osmesa with libosmesa6."
            ) from None
        m = self.model
        name = lambda kind, n: mujoco.mj_name2id(m, kind, n)  # noqa: E731
        self._floor = name(mujoco.mjtObj.mjOBJ_GEOM, "floor")
        self._boxes = [name(mujoco.mjtObj.mjOBJ_GEOM, f"box{i}") for i in range(max_boxes)]
        self._cyls = [name(mujoco.mjtObj.mjOBJ_GEOM, f"cyl{i}") for i in range(max_cylinders)]
        self._materials = {m.material(i).name: i for i in range(m.nmat)}
        self._lights = [name(mujoco.mjtObj.mjOBJ_LIGHT, f"light{i}") for i in range(3)]
        self._segment_of_geom = np.zeros(m.ngeom + 1, np.uint16)  # index geom id + 1 (background -1 -> 0)
        # The compiler marks slots created without rotation as sharing their body's frame, and kinematics
        # would then ignore the orientations written per scene.
        m.geom_sameframe[self._boxes + self._cyls] = 0
        self.scene: Scene | None = None

    def close(self) -> None:
        """Release the GL context."""
        self._view.close()

    def __enter__(self) -> SceneRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def set_scene(self, scene: Scene) -> None:
        """Load ``scene`` into the template's slots (in place: no recompilation).

        Raises:
            ConfigError: when the scene has more boxes or cylinders than the renderer has slots.
        """
        m, mj = self.model, self._mj
        boxes = [i for i, p in enumerate(scene.primitives) if p.shape == "box"]
        cyls = [i for i, p in enumerate(scene.primitives) if p.shape == "cylinder"]
        if len(boxes) > len(self._boxes) or len(cyls) > len(self._cyls):
            raise ConfigError(
                f"scene {scene.scene_id}: {len(boxes)} boxes and {len(cyls)} cylinders exceed the renderer's "
                f"{len(self._boxes)} and {len(self._cyls)} slots (SceneRenderer(max_boxes=, max_cylinders=))"
            )
        seg = np.zeros(m.ngeom + 1, np.uint16)
        seg[self._floor + 1] = SEGMENT_FLOOR
        for slots, members in ((self._boxes, boxes), (self._cyls, cyls)):
            for k, geom in enumerate(slots):
                if k >= len(members):
                    m.geom_pos[geom] = (0.0, 0.0, _HIDDEN_Z)
                    m.geom_size[geom] = 0.001
                    m.geom_rbound[geom] = 0.002
                    continue
                p = scene.primitives[members[k]]
                half_h = p.size[2] / 2
                m.geom_pos[geom] = (p.x, p.y, p.z_min + half_h)
                m.geom_quat[geom] = (math.cos(p.yaw / 2), 0.0, 0.0, math.sin(p.yaw / 2))
                if p.shape == "box":
                    m.geom_size[geom] = (p.size[0] / 2, p.size[1] / 2, half_h)
                else:
                    m.geom_size[geom] = (p.size[0], half_h, 0.0)
                # Bounds used for culling and shadows must follow the new size.
                half_extent = m.geom_size[geom] if p.shape == "box" else (p.size[0], p.size[0], half_h)
                m.geom_aabb[geom] = (0.0, 0.0, 0.0, *half_extent)
                m.geom_rbound[geom] = float(np.linalg.norm(half_extent))
                m.geom_matid[geom] = self._materials[f"wall_{p.texture}"] if p.texture else -1
                m.geom_rgba[geom] = (*p.rgb, 1.0)
                seg[geom + 1] = 2 + members[k]
        # A finite floor under everything: an infinite plane costs more to draw.
        reach = np.array([(p.x, p.y, max(p.size[0], p.size[1])) for p in scene.primitives]).reshape(-1, 3)
        lo = (reach[:, :2] - reach[:, 2:]).min(axis=0) - 1.0 if len(reach) else np.full(2, -20.0)
        hi = (reach[:, :2] + reach[:, 2:]).max(axis=0) + 1.0 if len(reach) else np.full(2, 20.0)
        m.geom_pos[self._floor] = (*((lo + hi) / 2), 0.0)
        m.geom_size[self._floor] = (*((hi - lo) / 2), 5.0)
        m.geom_rbound[self._floor] = float(np.linalg.norm((hi - lo) / 2))
        look = scene.appearance
        floor_mat = self._materials[f"floor_{look.floor_texture}"]
        m.geom_matid[self._floor] = floor_mat
        m.mat_rgba[floor_mat] = (*look.floor_rgb, 1.0)
        repeat = 1.0 / look.floor_texture_scale_m
        m.mat_texrepeat[floor_mat] = (repeat, repeat)
        for i, light in enumerate(self._lights):
            active = i < len(look.lights)
            m.light_active[light] = active
            if active:
                spec = look.lights[i]
                m.light_dir[light] = np.asarray(spec.direction) / np.linalg.norm(spec.direction)
                m.light_diffuse[light] = spec.rgb
                m.light_castshadow[light] = spec.cast_shadow
        m.vis.headlight.ambient[:] = look.ambient
        mj.mj_forward(m, self.data)
        self._segment_of_geom = seg
        self.scene = scene

    def render(self, camera: CalibratedCamera, pose: Pose2D, rng: np.random.Generator | None = None) -> RenderedFrame:
        """Render the current scene from a robot at ``pose`` carrying ``camera``.

        Args:
            camera: intrinsics (square pixels, centred principal point, the renderer's size) and mount.
            pose: robot base pose in the world frame.
            rng: randomness for exposure noise and motion blur (none applied without it).

        Raises:
            ConfigError: intrinsics MuJoCo cannot render, or no scene loaded.
        """
        if self.scene is None:
            raise ConfigError("SceneRenderer.render: call set_scene first")
        k = camera.intrinsics
        if (k.width, k.height) != (self.width, self.height):
            raise ConfigError(f"camera is {k.width}x{k.height}, renderer is {self.width}x{self.height}")
        if not (
            math.isclose(k.fx, k.fy)
            and math.isclose(k.cx, (k.width - 1) / 2)
            and math.isclose(k.cy, (k.height - 1) / 2)
        ):
            raise ConfigError(
                f"MuJoCo renders square pixels with a centred principal point; got fx={k.fx}, fy={k.fy}, "
                f"cx={k.cx}, cy={k.cy} for {k.width}x{k.height}"
            )
        m, d = self.model, self.data
        m.cam_fovy[0] = math.degrees(2 * math.atan((k.height / 2) / k.fy))
        c, s = math.cos(pose.yaw), math.sin(pose.yaw)
        world_base = np.array([[c, -s, 0, pose.x], [s, c, 0, pose.y], [0, 0, 1, 0], [0, 0, 0, 1]])
        world_optical = world_base @ optical_to_base(camera.mount)
        d.cam_xpos[0] = world_optical[:3, 3]
        # MuJoCo cameras look along -z with +y up: (x, -y, -z) of the optical frame.
        d.cam_xmat[0] = (world_optical[:3, :3] @ np.diag([1.0, -1.0, -1.0])).ravel()
        rgb, geom_ids, depth = self._view.render(d)
        segment = self._segment_of_geom[geom_ids + 1]
        depth = np.where(segment != SEGMENT_NONE, depth, 0.0).astype(np.float32)
        if rng is not None:
            rgb = _camera_effects(rgb, self.scene, rng)
        return RenderedFrame(rgb=np.ascontiguousarray(rgb), depth=depth, segment=segment)


class _OffscreenView:
    """Offscreen MuJoCo rendering from the model's camera 0 with the public low-level API.

    Two passes per frame: a shaded colour pass, and one pass with segmentation colours from which both the
    geom ids and the depth buffer are read (``mujoco.Renderer`` would draw the scene once more for depth).
    """

    def __init__(self, mujoco, model, width: int, height: int) -> None:
        self._mj, self._model = mujoco, model
        self._gl = mujoco.GLContext(width, height)
        self._gl.make_current()
        self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._context)
        self._context.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._scene = mujoco.MjvScene(model, maxgeom=model.ngeom + 16)
        self._option = mujoco.MjvOption()
        self._perturb = mujoco.MjvPerturb()
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = 0
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._rgb = np.empty((height, width, 3), np.uint8)
        self._ids = np.empty((height, width, 3), np.uint8)
        self._depth = np.empty((height, width), np.float32)

    def render(self, data) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rgb uint8 (H, W, 3), geom id int (H, W) with -1 = background, z-depth float32 (H, W) metres)."""
        mj, scene, flags = self._mj, self._scene, self._mj.mjtRndFlag
        self._gl.make_current()
        mj.mjv_updateScene(self._model, data, self._option, self._perturb, self._camera, mj.mjtCatBit.mjCAT_ALL, scene)
        mj.mjr_render(self._rect, scene, self._context)
        mj.mjr_readPixels(self._rgb, None, self._rect, self._context)
        scene.flags[flags.mjRND_SEGMENT] = scene.flags[flags.mjRND_IDCOLOR] = True
        try:
            mj.mjr_render(self._rect, scene, self._context)
            mj.mjr_readPixels(self._ids, self._depth, self._rect, self._context)
        finally:
            scene.flags[flags.mjRND_SEGMENT] = scene.flags[flags.mjRND_IDCOLOR] = False
        # Segmentation colours encode scene-geom index + 1; map them to model geom ids.
        segid = self._ids[..., 0].astype(np.int32) | self._ids[..., 1].astype(np.int32) << 8
        segid |= self._ids[..., 2].astype(np.int32) << 16
        to_geom = np.full(scene.ngeom + 1, -1, np.int32)
        for g in scene.geoms[: scene.ngeom]:
            if g.segid >= 0 and g.objtype == mj.mjtObj.mjOBJ_GEOM:
                to_geom[g.segid + 1] = g.objid
        geom_ids = to_geom[np.clip(segid, 0, scene.ngeom)]
        # Depth buffer -> metric z-depth (as mujoco.Renderer does for a perspective camera).
        extent = self._model.stat.extent
        near, far = self._model.vis.map.znear * extent, self._model.vis.map.zfar * extent
        c_coef = 0.5 * (far + near) / (far - near) - 0.5
        d_coef = (far * near) / (far - near)
        depth = (d_coef / (self._depth.astype(np.float64) + c_coef)).astype(np.float32)
        # OpenGL rows run bottom-up.
        return self._rgb[::-1].copy(), geom_ids[::-1], depth[::-1]

    def close(self) -> None:
        self._context.free()
        self._gl.free()


def _camera_effects(rgb: np.ndarray, scene: Scene, rng: np.random.Generator) -> np.ndarray:
    """Exposure change, sensor noise and the scene's optional horizontal motion blur."""
    look = scene.appearance
    gain = 1.0 + rng.normal(0.0, look.exposure_noise) if look.exposure_noise > 0 else 1.0
    exposed = cv2.LUT(rgb, np.clip(np.arange(256) * gain, 0, 255).astype(np.uint8))
    noise = rng.integers(-4, 5, rgb.shape, dtype=np.int16)  # sensor noise, uniform +-4 levels
    out = np.clip(exposed.astype(np.int16) + noise, 0, 255).astype(np.uint8)
    if look.motion_blur_px >= 1.0:
        n = round(look.motion_blur_px)
        out = cv2.filter2D(out, -1, np.full((1, n), 1.0 / n, np.float32))
    return out
