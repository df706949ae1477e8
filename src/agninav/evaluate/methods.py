"""The benchmark's methods: which scan source, planner and c_e each drives with (:data:`METHODS`), and the
optional packages they need."""

from __future__ import annotations

from dataclasses import dataclass

from agninav.errors import ConfigError

SCAN_SOURCES = ("network", "gt", "lidar", "orbslam", "camera")
PLANNERS = ("dclp", "dclp-no-backup", "dclp-blind-backup", "dclp-unshielded", "dwa", "e2e")


@dataclass(frozen=True)
class MethodSpec:
    """How one compared method senses and plans."""

    scan: str
    """``network`` (a perception network), ``gt`` (perfect depth + column-min), ``lidar`` (2D LiDAR) or
    ``orbslam`` (monocular ORB-SLAM3 on a pre-built map of the scene; the scan is that map's occupancy at
    H_max seen from its pose, and the planner follows an A* path: :mod:`agninav.baselines.orbslam_nav`) or
    ``camera`` (no scan: the planner reads the image itself, :class:`agninav.evaluate.sensing.CameraOnly`)."""
    planner: str = "dclp"
    """``dclp`` (DRL-DCLP behind the safety shield as deployed, :func:`agninav.planner.dclp.default_shield`),
    ``dclp-no-backup`` (the shield does not back a held robot up), ``dclp-blind-backup`` (it backs up without
    keeping the footprint over seen floor), ``dclp-unshielded``, ``dwa`` (the DWA baseline) or ``e2e`` (the
    end-to-end image policy, :mod:`agninav.baselines.e2e`: with the ``camera`` scan source only)."""
    model: str = "default"
    """Perception model (for ``e2e``: the policy): a built-in name, or "" when the user must give one
    (``models``)."""
    rule: str = "colmin"
    """For a depth network: ``colmin`` or ``centerrow``."""
    mismatch: str = ""
    """Configuration-mismatch control: ``h_max`` or ``footprint`` of another robot given to a correct robot."""
    subgoal: bool = True
    """The planner's stall recoveries, as deployed (:class:`agninav.planner.dclp.DclpPlanner`): a stalled or held
    robot is given subgoals over its scan memory (:mod:`agninav.planner.subgoal`) and first turned in place
    toward them; False for the ablation."""
    odometry: bool = True
    """The perception network is given the trial's odometry (a multi-frame I2S reads it); False for the ablation:
    its single-frame answer."""
    about: str = ""

    def __post_init__(self) -> None:
        for name, value, allowed in (("scan", self.scan, SCAN_SOURCES), ("planner", self.planner, PLANNERS)):
            if value not in allowed:
                raise ConfigError(f"MethodSpec.{name} = {value!r}: unknown; choose from {list(allowed)}")
        if (self.scan == "camera") != (self.planner == "e2e"):
            raise ConfigError(f"MethodSpec scan {self.scan!r}, planner {self.planner!r}: e2e and camera go together")


METHODS = {
    "agninav": MethodSpec("network", about="I2S + DRL-DCLP"),
    "depth-colmin": MethodSpec("network", model="i2s-tiny-depth", about="monocular depth + column-min + DRL-DCLP"),
    "depth-centerrow": MethodSpec(
        "network", model="i2s-tiny-depth", rule="centerrow", about="monocular depth, centre row + DRL-DCLP"
    ),
    "gt-depth-colmin": MethodSpec("gt", about="perfect depth camera + column-min + DRL-DCLP (upper bound)"),
    "lidar-2d": MethodSpec("lidar", about="planar LiDAR at 0.30 m + DRL-DCLP"),
    "agninav-dwa": MethodSpec("network", planner="dwa", about="I2S + DWA"),
    "orbslam3-dwa": MethodSpec(
        "orbslam",
        planner="dwa",
        subgoal=False,
        about="monocular ORB-SLAM3 on a pre-built map + A* on the occupancy at H_max + DWA along the path "
        "(the paper's ORB-SLAM3 + TEB; GPL extra: pip install -e '.[orbslam]')",
    ),
    "e2e": MethodSpec(
        "camera",
        planner="e2e",
        model="e2e-dmr1",
        subgoal=False,
        about="end-to-end: RGB image, goal and velocity to (v, w), imitating DRL-DCLP with DAgger on DMR1 only "
        "(the paper's E2E DRL; agninav.baselines.e2e)",
    ),
    "agninav-unshielded": MethodSpec(
        "network", planner="dclp-unshielded", about="ablation: I2S + DRL-DCLP without the safety shield"
    ),
    "agninav-no-recovery": MethodSpec(
        "network",
        subgoal=False,
        about="ablation: I2S + DRL-DCLP without the stall recoveries (subgoals over the memory, the turn in place)",
    ),
    "agninav-single-frame": MethodSpec(
        "network", odometry=False, about="ablation: I2S without odometry (its single-frame answer) + DRL-DCLP"
    ),
    "agninav-no-backup": MethodSpec(
        "network", planner="dclp-no-backup", about="ablation: I2S + DRL-DCLP, the shield not backing a held robot up"
    ),
    "agninav-blind-backup": MethodSpec(
        "network",
        planner="dclp-blind-backup",
        about="ablation: I2S + DRL-DCLP, the shield backing a held robot up over unseen floor too",
    ),
    "i2s-centerrow-labels": MethodSpec("network", model="", about="ablation: I2S trained on centre-row labels"),
    "i2s-single-height": MethodSpec("network", model="", about="ablation: I2S trained at one H_max"),
    "i2s-scan-only": MethodSpec("network", model="", about="ablation: I2S trained without the depth stage"),
    "i2s-static": MethodSpec("network", model="", about="ablation: I2S trained with static loss weights"),
    "mismatch-hmax": MethodSpec("network", mismatch="h_max", about="control: another robot's H_max"),
    "mismatch-footprint": MethodSpec("network", mismatch="footprint", about="control: another robot's footprint"),
}
"""Every method ``agninav benchmark --methods`` knows."""
DEFAULT_METHODS = ("agninav", "depth-colmin", "depth-centerrow", "gt-depth-colmin", "lidar-2d", "agninav-dwa")
QUICK_METHODS = ("agninav", "gt-depth-colmin", "lidar-2d", "agninav-dwa")


def check_method_extras(methods) -> None:
    """Check that the optional packages the methods need are installed (and build the ORB vocabulary once,
    before the workers would each build it).

    Raises:
        ConfigError: naming the install command of a missing extra.
    """
    if not any(METHODS[m].scan == "orbslam" for m in methods):
        return
    from agninav.baselines.orb_vocabulary import vocabulary_path
    from agninav.baselines.orbslam import OrbSlamUnavailableError, import_pyorbslam3

    try:
        import_pyorbslam3()
    except OrbSlamUnavailableError as exc:
        names = [m for m in methods if METHODS[m].scan == "orbslam"]
        raise ConfigError(f"methods {names}: {exc}") from None
    vocabulary_path()
