"""A thin wrapper of ORB-SLAM3 (``pyorbslam3``) for the paper's "ORB-SLAM3 + map-based planner" baseline.

``pyorbslam3`` (GPL-3.0) is an optional extra, ``pip install -e '.[orbslam]'``, imported only when an
:class:`OrbSlamTracker` is built. The tracker writes ORB-SLAM3's settings file (the ``File.version: "1.0"``
format read by ``ORB_SLAM3::Settings``) from a :class:`~agninav.config.CalibratedCamera`, and takes a
vocabulary file: the upstream ``ORBvoc.txt`` through ``$PYORBSLAM3_VOCAB``, or the project's own
(:func:`agninav.baselines.orb_vocabulary.vocabulary_path`, less capable; see that module).

Frames: ORB-SLAM3's map frame is the optical frame (x right, y down, z forward) of its first keyframe, in
metres with RGB-D and in an arbitrary scale with a monocular camera (align it to the world once, e.g. with
:func:`umeyama`). Poses are ``T_map_camera``: optical-frame points of the current camera to map points.

ORB-SLAM3 ends the process (``exit(-1)``) on a settings file it cannot read or a vocabulary it cannot load,
so both are checked here before it sees them.
"""

from __future__ import annotations

import enum
import logging
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agninav.config import CalibratedCamera
from agninav.errors import AgniNavError, ConfigError, InputError

log = logging.getLogger(__name__)

INSTALL_HINT = "pip install -e '.[orbslam]'"
MODES = ("monocular", "rgbd")


class OrbSlamUnavailableError(AgniNavError, ImportError):
    """``pyorbslam3`` (the optional ``orbslam`` extra) is not installed or cannot be imported."""


class TrackState(enum.Enum):
    """ORB-SLAM3's tracking state of a frame, in the project's words.

    ``NOT_INITIALISED`` covers ORB-SLAM3's SYSTEM_NOT_READY, NO_IMAGES_YET and NOT_INITIALIZED (no map yet);
    ``OK`` covers OK and OK_KLT; ``RECENTLY_LOST`` is ORB-SLAM3's grace period in which it still reports a
    pose (predicted by its motion model) and tries to relocalise; ``LOST`` has no pose: ORB-SLAM3's LOST, or
    RECENTLY_LOST for longer than :attr:`OrbSlamConfig.recently_lost_s` (ORB-SLAM3 never leaves
    RECENTLY_LOST in localization mode). While mapping, ORB-SLAM3 follows a LOST frame with a new map
    (or, when the map has fewer than 10 keyframes, a reset), so the next frames are NOT_INITIALISED.
    """

    OK = "ok"
    RECENTLY_LOST = "recently_lost"
    LOST = "lost"
    NOT_INITIALISED = "not_initialised"


_STATE_OF = {
    "SYSTEM_NOT_READY": TrackState.NOT_INITIALISED,
    "NO_IMAGES_YET": TrackState.NOT_INITIALISED,
    "NOT_INITIALIZED": TrackState.NOT_INITIALISED,
    "OK": TrackState.OK,
    "OK_KLT": TrackState.OK,
    "RECENTLY_LOST": TrackState.RECENTLY_LOST,
    "LOST": TrackState.LOST,
}


def import_pyorbslam3():
    """The ``pyorbslam3`` module.

    Raises:
        OrbSlamUnavailableError: naming the install command when it is missing or broken.
    """
    try:
        import pyorbslam3
    except ImportError as exc:
        raise OrbSlamUnavailableError(
            f"the ORB-SLAM3 baseline needs pyorbslam3 (GPL-3.0, optional): {INSTALL_HINT} ({exc})"
        ) from None
    return pyorbslam3


@dataclass(frozen=True)
class OrbSlamConfig:
    """ORB-SLAM3 options that the settings file carries besides the camera."""

    mode: str = "monocular"
    """``monocular`` or ``rgbd`` (depth in metres, 0 = none)."""
    fps: int = 15
    """Frame rate, Hz (ORB-SLAM3 uses it to space keyframes and for the motion model's limits)."""
    n_features: int = 1000
    """ORB features per frame (``ORBextractor.nFeatures``)."""
    scale_factor: float = 1.2
    """ORB pyramid scale (``ORBextractor.scaleFactor``)."""
    n_levels: int = 8
    """ORB pyramid levels (``ORBextractor.nLevels``)."""
    ini_fast: int = 12
    """FAST threshold tried first in each cell (``ORBextractor.iniThFAST``). ORB-SLAM3's examples use 20 and 7;
    on the project's renders (weak-contrast procedural textures) a monocular map then never initialises, and
    12 and 5 are what it needs (tests/test_orbslam.py)."""
    min_fast: int = 5
    """FAST threshold in cells where the first finds nothing (``ORBextractor.minThFAST``)."""
    rgbd_baseline_m: float = 0.08
    """Virtual stereo baseline of RGB-D mode, metres (``Stereo.b``): with ``close_depth_factor`` it sets the
    depth below which a point is "close" (triangulated from one frame)."""
    close_depth_factor: float = 40.0
    """``Stereo.ThDepth``: close points lie within this many baselines (40 x 0.08 m = 3.2 m)."""
    recently_lost_s: float = 3.0
    """After this long in RECENTLY_LOST the tracker reports LOST, seconds. ORB-SLAM3 itself does so after 3 s
    while mapping, but in localization mode it stays RECENTLY_LOST (with a dead-reckoned pose) for ever."""

    def __post_init__(self) -> None:
        checks = (
            ("mode", self.mode in MODES, f"must be one of {MODES}"),
            ("fps", 1 <= self.fps <= 1000, "must be in [1, 1000] Hz"),
            ("n_features", self.n_features >= 100, "must be >= 100"),
            ("scale_factor", 1.0 < self.scale_factor < 4.0, "must be in (1, 4)"),
            ("n_levels", 1 <= self.n_levels <= 16, "must be in [1, 16]"),
            ("ini_fast", 1 <= self.ini_fast <= 255, "must be in [1, 255]"),
            ("min_fast", 1 <= self.min_fast <= self.ini_fast, "must be in [1, ini_fast]"),
            ("rgbd_baseline_m", self.rgbd_baseline_m > 0.0, "must be > 0 m"),
            ("close_depth_factor", self.close_depth_factor > 0.0, "must be > 0"),
            ("recently_lost_s", self.recently_lost_s > 0.0, "must be > 0 s"),
        )
        for name, ok, requirement in checks:
            if not ok:
                raise ConfigError(f"OrbSlamConfig.{name} = {getattr(self, name)!r}: {requirement}")


def settings_yaml(camera: CalibratedCamera, config: OrbSlamConfig) -> str:
    """ORB-SLAM3's settings file (OpenCV YAML, ``File.version: "1.0"``) for a distortion-free pinhole camera.

    ORB-SLAM3 reads pixel centres at integer coordinates, as the project does, so the intrinsics go in as
    they are. Colour frames are RGB (``Camera.RGB: 1``).
    """
    k = camera.intrinsics
    lines = [
        "%YAML:1.0",
        "# Written by agninav.baselines.orbslam from a CalibratedCamera.",
        'File.version: "1.0"',
        'Camera.type: "PinHole"',
        f"Camera1.fx: {k.fx:.6f}",
        f"Camera1.fy: {k.fy:.6f}",
        f"Camera1.cx: {k.cx:.6f}",
        f"Camera1.cy: {k.cy:.6f}",
        f"Camera.width: {k.width}",
        f"Camera.height: {k.height}",
        f"Camera.fps: {config.fps}",
        "Camera.RGB: 1",
        f"ORBextractor.nFeatures: {config.n_features}",
        f"ORBextractor.scaleFactor: {config.scale_factor:.6f}",
        f"ORBextractor.nLevels: {config.n_levels}",
        f"ORBextractor.iniThFAST: {config.ini_fast}",
        f"ORBextractor.minThFAST: {config.min_fast}",
    ]
    # ORB-SLAM3's Settings requires the viewer's keys even without a viewer (it exits when one is missing).
    lines += [
        "Viewer.KeyFrameSize: 0.05",
        "Viewer.KeyFrameLineWidth: 1.0",
        "Viewer.GraphLineWidth: 0.9",
        "Viewer.PointSize: 2.0",
        "Viewer.CameraSize: 0.08",
        "Viewer.CameraLineWidth: 3.0",
        "Viewer.ViewpointX: 0.0",
        "Viewer.ViewpointY: -0.7",
        "Viewer.ViewpointZ: -1.8",
        "Viewer.ViewpointF: 500.0",
    ]
    if config.mode == "rgbd":
        lines += [
            "RGBD.DepthMapFactor: 1.0",  # depth arrives in metres
            f"Stereo.ThDepth: {config.close_depth_factor:.6f}",
            f"Stereo.b: {config.rgbd_baseline_m:.6f}",
        ]
    return "\n".join(lines) + "\n"


def check_vocabulary_file(path: str | os.PathLike) -> Path:
    """Check the first line of a DBoW2 text vocabulary as ORB-SLAM3's loader would (it exits on failure).

    Raises:
        ConfigError: naming the file when it is missing or its header is not ``k L scoring weighting`` with
            DBoW2's ranges.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"vocabulary {path}: no such file")
    if path.suffix == ".bin":
        return path  # DBoW2's binary form, loaded as is
    try:
        with path.open("rb") as f:
            head = f.readline(200).decode("ascii", "replace").split()
    except OSError as exc:
        raise ConfigError(f"vocabulary {path}: cannot read ({exc.strerror})") from None
    ok = len(head) == 4 and all(t.isdigit() for t in head)
    if ok:
        k, levels, scoring, weighting = (int(t) for t in head)
        ok = 0 <= k <= 20 and 1 <= levels <= 10 and scoring <= 5 and weighting <= 3
    if not ok:
        raise ConfigError(
            f"vocabulary {path}: first line {' '.join(head)!r} is not DBoW2's 'k L scoring weighting' "
            "(build one with agninav.baselines.orb_vocabulary or set PYORBSLAM3_VOCAB to ORBvoc.txt)"
        )
    return path


class OrbSlamTracker:
    """ORB-SLAM3 on one camera: feed frames, get the tracking state and pose.

    Args:
        camera: intrinsics (distortion-free pinhole) of the frames that will be tracked.
        vocabulary: DBoW2 vocabulary file (text ``.txt`` or binary ``.bin``).
        config: ORB-SLAM3 options.
        workdir: where to write the settings file (default: a temporary folder removed by :meth:`close`).

    Raises:
        OrbSlamUnavailableError: without pyorbslam3.
        ConfigError: for a vocabulary file that ORB-SLAM3 could not load.
    """

    def __init__(
        self,
        camera: CalibratedCamera,
        vocabulary: str | os.PathLike,
        config: OrbSlamConfig | None = None,
        *,
        workdir: str | os.PathLike | None = None,
    ) -> None:
        pos = import_pyorbslam3()
        self.camera = camera
        self.config = config or OrbSlamConfig()
        vocabulary = check_vocabulary_file(vocabulary)
        self._tmp = None if workdir is not None else tempfile.TemporaryDirectory(prefix="agninav-orbslam-")
        folder = Path(workdir if workdir is not None else self._tmp.name)
        folder.mkdir(parents=True, exist_ok=True)
        self.settings_path = folder / "orbslam3_settings.yaml"
        self.settings_path.write_text(settings_yaml(camera, self.config))
        sensor = pos.Sensor.MONOCULAR if self.config.mode == "monocular" else pos.Sensor.RGBD
        self._slam = pos.Slam(str(vocabulary), str(self.settings_path), sensor, use_viewer=False)
        self._last_time = -math.inf
        self._lost_since: float | None = None
        self._localization = False
        self.slam_lost = False
        """The last frame was ORB-SLAM3's own LOST (not the grace period run out: see :class:`TrackState`)."""

    @property
    def localization_only(self) -> bool:
        """Whether mapping is stopped (:meth:`localization_mode`)."""
        return self._localization

    def track(
        self, rgb: np.ndarray, time_s: float, depth: np.ndarray | None = None
    ) -> tuple[TrackState, np.ndarray | None]:
        """Track one frame.

        Args:
            rgb: (H, W, 3) uint8 RGB (or (H, W) uint8 grey) at the camera's size.
            time_s: timestamp, seconds, strictly increasing.
            depth: (H, W) float32 z-depth in metres (0 = none), required in RGB-D mode and refused otherwise.

        Returns:
            (state, T_map_camera as a (4, 4) float64 array, or None when there is no pose: states other than
            OK and RECENTLY_LOST).

        Raises:
            InputError: for an image of the wrong size or dtype, a missing or unexpected depth, or a
                timestamp that does not increase.
        """
        image = np.asarray(rgb)
        if image.dtype != np.uint8 or image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] != 3):
            raise InputError(f"rgb: expected (H, W, 3) or (H, W) uint8, got {image.shape} {image.dtype}")
        self.camera.intrinsics.check_image(image.shape, "rgb")
        if not math.isfinite(time_s) or time_s <= self._last_time:
            raise InputError(f"time_s = {time_s!r}: must be finite and greater than the last ({self._last_time})")
        if self.config.mode == "rgbd":
            if depth is None:
                raise InputError("depth: RGB-D mode needs a depth image with every frame")
            d = np.asarray(depth, np.float32)
            self.camera.intrinsics.check_image(d.shape, "depth")
            d = np.where(np.isfinite(d) & (d > 0), d, 0.0).astype(np.float32)
            result = self._slam.track_rgbd(np.ascontiguousarray(image), d, float(time_s))
        else:
            if depth is not None:
                raise InputError("depth: given to a monocular tracker (use OrbSlamConfig(mode='rgbd'))")
            result = self._slam.track_monocular(np.ascontiguousarray(image), float(time_s))
        self._last_time = time_s
        self.slam_lost = result.state.name == "LOST"
        state = _STATE_OF.get(result.state.name, TrackState.LOST)
        if state is TrackState.RECENTLY_LOST:
            if self._lost_since is None:
                self._lost_since = time_s
            if time_s - self._lost_since > self.config.recently_lost_s:
                state = TrackState.LOST
        else:
            self._lost_since = None
        pose = None if not result.pose_valid or result.pose_wc is None else np.array(result.pose_wc, np.float64)
        if state is not TrackState.OK and state is not TrackState.RECENTLY_LOST:
            pose = None
        return state, pose

    def tracked_points(self) -> int:
        """Map points of the last frame (a measure of tracking strength)."""
        return len(self._slam.tracked_map_points())

    def localization_mode(self, on: bool) -> None:
        """Stop (``on``) or resume local mapping: with it on, frames are tracked against the existing map only."""
        if on:
            self._slam.activate_localization_mode()
        else:
            self._slam.deactivate_localization_mode()
        self._localization = bool(on)

    def reset(self) -> None:
        """Forget the map (all of the atlas); the next frames initialise a new one."""
        self._slam.reset()
        self._last_time = -math.inf
        self._lost_since = None

    def save_trajectory_tum(self, path: str | os.PathLike) -> None:
        """Write the keyframe trajectory in TUM format (``t x y z qx qy qz qw``); call after :meth:`close`."""
        self._slam.save_keyframe_trajectory_tum(os.fspath(path))

    def close(self) -> None:
        """Stop ORB-SLAM3's threads and remove the temporary settings folder."""
        if not self._slam.is_shutdown():
            self._slam.shutdown()
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def __enter__(self) -> OrbSlamTracker:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def umeyama(source: np.ndarray, target: np.ndarray, with_scale: bool = True) -> tuple[float, np.ndarray, np.ndarray]:
    """Similarity (s, R, t) minimising sum |target_i - (s R source_i + t)|^2 (Umeyama 1991).

    Args:
        source, target: (N, 3) corresponding points, N >= 3 and not collinear.
        with_scale: estimate the scale (monocular); fixed to 1 otherwise.

    Returns:
        (scale, (3, 3) rotation, (3,) translation).

    Raises:
        InputError: for mismatched or too few points.
    """
    src, dst = np.asarray(source, np.float64), np.asarray(target, np.float64)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3 or len(src) < 3:
        raise InputError(f"umeyama: need two (N, 3) arrays with N >= 3, got {src.shape} and {dst.shape}")
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    xs, xd = src - mu_s, dst - mu_d
    cov = xd.T @ xs / len(src)
    u, sigma, vt = np.linalg.svd(cov)
    flip = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        flip[2, 2] = -1.0
    rotation = u @ flip @ vt
    var_s = (xs**2).sum() / len(src)
    scale = float(np.trace(np.diag(sigma) @ flip) / var_s) if with_scale and var_s > 0 else 1.0
    translation = mu_d - scale * rotation @ mu_s
    return scale, rotation, translation
