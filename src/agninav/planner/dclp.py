"""DRL-DCLP: the dimension-configurable SAC local planner (stable-baselines3 with a PointNet extractor).

Each scan bin becomes a point (sin a, cos a, 1/(d - beta), L1, L2, W/2) with a trainable beta in (0, r_min),
and so does each bin of the 360 deg scan memory (:mod:`agninav.planner.memory`: what left the camera's
view in the last 5 s; a point set, so PointNet takes the extra points as they are); shared point-wise
layers (6-16-32-64, applied to every bin; the paper's public code uses 32-64-128, 4x
the compute of what trains in hours on two CPU cores) and max pooling give a footprint-aware obstacle
feature, joined with the goal (distance, sin and cos of its bearing), the current (v, w) relative to the
limits, and the limits themselves. SB3's SAC puts its actor and twin critics (MLPs) on top. One policy
serves every footprint and limit set.

:class:`DclpPlanner` deploys a trained policy behind the interface it shares with the DWA baseline
(:class:`agninav.planner.local.LocalPlanner`): ``act(scan, goal, velocity, footprint, limits) -> (v, w)``,
with the safety rules of ``docs/planner.md`` and, by default, the safety shield.
"""

from __future__ import annotations

import logging
import math
import os
import zipfile
from pathlib import Path
from typing import Literal

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env.base_vec_env import VecEnv
from stable_baselines3.sac.policies import SACPolicy
from torch import nn

from agninav.errors import InputError
from agninav.planner.env import OBS, BatchedNavEnv, EnvConfig, observation_bounds
from agninav.planner.local import LocalPlanner
from agninav.planner.memory import MEMORY_ANGLES
from agninav.planner.sampling import A_RANGE, ALPHA_RANGE, V_RANGE, W_RANGE
from agninav.planner.shield import ShieldConfig
from agninav.planner.subgoal import SubgoalConfig

log = logging.getLogger(__name__)

CAMERA_SHIELD = ShieldConfig(backup=True, seen_only="recovering")
"""The shield behind a forward camera's scan: the back-up, over seen floor only while it recovers. What a
held robot backs into and what its corners sweep as it turns away lie beside it, mostly outside the camera's
view: the back-up alone cost about as many collisions as it won successes in the closed loop; kept over floor
the scans showed free, it freed more robots than it cost collisions (docs/results/planner-history-2026-12.md)."""
ALL_ROUND_SHIELD = ShieldConfig(backup=True)
"""The shield behind a 360 deg scan: the back-up. The scan sees where the robot backs and turns; in the 2D world
the back-up raised success at no collisions (the built-in 360 deg policy's card)."""


def default_shield(fov_deg: float) -> ShieldConfig:
    """The shield :class:`DclpPlanner` deploys by default for a ``fov_deg`` scan: :data:`ALL_ROUND_SHIELD`
    for 360 deg, :data:`CAMERA_SHIELD` for anything narrower."""
    return ALL_ROUND_SHIELD if fov_deg >= 360.0 else CAMERA_SHIELD


POLICY_DIR = Path(__file__).parent / "policies"
"""Built-in trained policies (``dclp-fov<deg>.zip``), each with a card (``.md``) saying how it was made."""


def default_policy_path(fov_deg: float = 80.0) -> Path:
    """The built-in policy for a scan of ``fov_deg`` degrees.

    Raises:
        InputError: when there is none for that field of view (the message lists those that exist).
    """
    path = POLICY_DIR / f"dclp-fov{fov_deg:g}.zip"
    if not path.is_file():
        have = sorted(p.stem for p in POLICY_DIR.glob("*.zip"))
        raise InputError(f"no built-in policy for a {fov_deg:g} deg scan; built-in: {have}")
    return path


class DclpFeatures(BaseFeaturesExtractor):
    """PointNet-style footprint-aware scan encoder plus goal, velocity and limits (paper III-C)."""

    def __init__(
        self,
        observation_space: gym.spaces.Box,
        bin_angles: list[float],
        range_min: float = 0.1,
        range_max: float = 5.0,
        widths: tuple[int, ...] = (16, 32, 64),
    ) -> None:
        super().__init__(observation_space, features_dim=widths[-1] + 3 + 2 + 4)
        angles = torch.as_tensor(np.concatenate([bin_angles, MEMORY_ANGLES]), dtype=torch.float32)
        self.register_buffer("sin_a", torch.sin(angles))
        self.register_buffer("cos_a", torch.cos(angles))
        self.range_min, self.range_max = range_min, range_max
        self.beta_logit = nn.Parameter(torch.zeros(()))
        layers, width = [], 6
        for out in widths:  # shared point-wise layers: a Linear on the last axis is a 1x1 convolution
            layers += [nn.Linear(width, out), nn.ReLU()]
            width = out
        self.points = nn.Sequential(*layers)
        self.register_buffer("limit_scale", torch.tensor([V_RANGE[1], W_RANGE[1], A_RANGE[1], ALPHA_RANGE[1]]))

    @property
    def beta(self) -> torch.Tensor:
        """The trainable offset beta in (0, range_min), metres."""
        return self.range_min * torch.sigmoid(self.beta_logit)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        scan = torch.cat([obs[:, OBS["scan"]], obs[:, OBS["memory"]]], dim=1).clamp(self.range_min, self.range_max)
        footprint, goal = obs[:, OBS["footprint"]], obs[:, OBS["goal"]]
        velocity, limits = obs[:, OBS["velocity"]], obs[:, OBS["limits"]]
        b, k = scan.shape
        points = torch.stack(
            [
                self.sin_a.expand(b, k),
                self.cos_a.expand(b, k),
                1.0 / (scan - self.beta),
                *(footprint[:, i : i + 1].expand(b, k) for i in range(3)),
            ],
            dim=2,
        )
        # max(relu(x)) == relu(max(x)) exactly: the last ReLU after the pooling saves a pass and its backward over
        # the largest tensor, batch x points x width, the costliest operations of a gradient step (72 -> 62 ms).
        obstacle = torch.relu(self.points[:-1](points).max(dim=1).values)
        goal_n = torch.cat([torch.log1p(goal[:, :1]), goal[:, 1:]], dim=1)
        velocity_n = velocity / limits[:, :2]
        return torch.cat([obstacle, goal_n, velocity_n, limits / self.limit_scale], dim=1)


class _DclpCritic(ContinuousCritic):
    """SB3's twin critic, less one wasted backward pass.

    SAC's actor loss differentiates Q(s, pi(s)) through the actions; the gradients it leaves in the critic's
    own parameters are discarded (zeroed before the next critic update). SB3 still builds the graph through the
    critic's features extractor there, and backpropagates through its point-wise layers (a gradient step: 60 ms
    with SB3's critic, 47 ms with this one, ``benchmarks/bench_planner.py``). So the features carry a graph only
    when the actions do not (the critic's own loss) and gradients are on at all (not the target's no-grad
    pass). The values, and so the training, are the same.
    """

    def forward(self, obs: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, ...]:
        own_loss = torch.is_grad_enabled() and not actions.requires_grad
        with torch.set_grad_enabled(own_loss and not self.share_features_extractor):
            features = self.extract_features(obs, self.features_extractor)
        q_input = torch.cat([features, actions], dim=1)
        return tuple(q_net(q_input) for q_net in self.q_networks)


class DclpSACPolicy(SACPolicy):
    """SB3's SAC policy with :class:`_DclpCritic`; parameters and saved state are SB3's own, so a policy saved
    with plain ``MlpPolicy`` loads into it (:func:`load_sac`)."""

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> ContinuousCritic:
        critic_kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        return _DclpCritic(**critic_kwargs).to(self.device)


class SB3BatchedEnv(VecEnv):
    """:class:`BatchedNavEnv` as a stable-baselines3 VecEnv (the whole batch steps in numpy at once)."""

    def __init__(self, env: BatchedNavEnv) -> None:
        self.env = env
        low, high = observation_bounds(env.config)
        super().__init__(
            env.n, gym.spaces.Box(low, high, dtype=np.float32), gym.spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        )
        self._actions = np.zeros((env.n, 2), np.float32)

    def reset(self):
        return self.env.reset()

    def step_async(self, actions) -> None:
        self._actions = actions

    def step_wait(self):
        obs, reward, terminated, truncated, infos = self.env.step(self._actions)
        for i in np.flatnonzero(truncated):
            infos[i]["TimeLimit.truncated"] = True
        return obs, reward, terminated | truncated, infos

    def close(self) -> None:
        return None

    def get_attr(self, attr_name, indices=None):
        return [getattr(self.env, attr_name)] * self.num_envs

    def set_attr(self, attr_name, value, indices=None) -> None:
        setattr(self.env, attr_name, value)

    def env_method(self, method_name, *args, indices=None, **kwargs):
        return [getattr(self.env, method_name)(*args, **kwargs)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * self.num_envs


def make_sac(
    env: VecEnv,
    config: EnvConfig,
    *,
    seed: int,
    tensorboard_log: str | None = None,
    policy: type[SACPolicy] | str = DclpSACPolicy,
    **sac_kwargs,
) -> SAC:
    """SAC with the DRL-DCLP extractor (separate extractors for actor and critics, SB3's default).

    ``policy``: :class:`DclpSACPolicy`, or SB3's ``"MlpPolicy"`` (the same network and training, a slower
    gradient step: the baseline of ``benchmarks/bench_planner.py``)."""
    policy_kwargs = {
        "features_extractor_class": DclpFeatures,
        "features_extractor_kwargs": {
            "bin_angles": config.bin_angles().tolist(),
            "range_min": config.range_min,
            "range_max": config.range_max,
        },
        "net_arch": [256, 256],
    }
    defaults = {
        "learning_rate": 3e-4,
        "buffer_size": 300_000,
        "batch_size": 128,
        "gamma": 0.99,
        "tau": 0.005,
        "learning_starts": 2_000,
        "train_freq": 1,
        "gradient_steps": 1,
    }
    return SAC(
        policy,
        env,
        policy_kwargs=policy_kwargs,
        seed=seed,
        tensorboard_log=tensorboard_log,
        device="cpu",
        verbose=0,
        **{**defaults, **sac_kwargs},
    )


def load_sac(path: str | Path, **kwargs) -> SAC:
    """A saved DRL-DCLP SAC model (``policy.zip``) on the CPU, with :class:`DclpSACPolicy` whatever policy class
    it was saved with (the built-in policies were saved with ``MlpPolicy``); ``kwargs`` go to ``SAC.load``.

    Raises:
        InputError: no such file, or a file that is not a readable SB3 policy zip (cut, corrupt, other model).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such policy file")
    custom = {"policy_class": DclpSACPolicy}
    if kwargs.get("env") is not None:  # the bounds are not learned: a policy saved with others still fits
        custom["observation_space"] = kwargs["env"].observation_space
    try:
        return SAC.load(path, device="cpu", custom_objects=custom, **kwargs)
    except (zipfile.BadZipFile, KeyError, ValueError, RuntimeError, EOFError, TypeError, AttributeError) as exc:
        raise InputError(f"{path}: not a readable DRL-DCLP policy ({type(exc).__name__}: {exc})") from None


def trained_fov_deg(model: SAC) -> float:
    """The scan field of view, degrees, whose bin angles the policy's extractor holds (what it was trained on)."""
    extractor = model.actor.features_extractor
    angles = torch.atan2(extractor.sin_a, extractor.cos_a)[: len(extractor.sin_a) - len(MEMORY_ANGLES)]
    step = float(torch.diff(angles).median()) if len(angles) > 1 else 2 * math.pi
    return math.degrees(step * len(angles))


def warn_on_fov_mismatch(model: SAC, fov_deg: float, source: str | os.PathLike) -> None:
    """Log a warning when a policy is used with a field of view other than the one it was trained on."""
    trained = trained_fov_deg(model)
    if abs(trained - fov_deg) > 1.0:
        log.warning(
            "%s was trained on a %.0f deg scan and is used at %.0f deg: its bins now point elsewhere (give the "
            "policy's --fov-deg, or one trained for this field of view)",
            source,
            trained,
            fov_deg,
        )


class DclpPlanner(LocalPlanner):
    """A trained DRL-DCLP policy for deployment: one robot, one command per call (rules: :class:`LocalPlanner`).

    The safety shield (:mod:`agninav.planner.shield`) is on unless ``shield=None``; ``"auto"`` (the default)
    picks :func:`default_shield` for ``config.fov_deg``: the shield backs a held robot up, behind a camera
    over floor its scans showed free. The stall recoveries (:mod:`agninav.planner.subgoal`: subgoals over the
    scan memory for a stalled or held robot, first a turn in place toward them) are on unless
    ``subgoal=None``; ``"auto"`` (the default) is ``SubgoalConfig()``.
    """

    def __init__(
        self,
        model: SAC,
        config: EnvConfig,
        shield: ShieldConfig | Literal["auto"] | None = "auto",
        subgoal: SubgoalConfig | Literal["auto"] | None = "auto",
    ) -> None:
        if isinstance(shield, str):
            if shield != "auto":
                raise InputError(f'shield = {shield!r}: give a ShieldConfig, None (no shield) or "auto"')
            shield = default_shield(config.fov_deg)
        if isinstance(subgoal, str):
            if subgoal != "auto":
                raise InputError(f'subgoal = {subgoal!r}: give a SubgoalConfig, None (no recoveries) or "auto"')
            subgoal = SubgoalConfig()
        super().__init__(config, shield, subgoal)
        self.model = model

    @classmethod
    def default(
        cls,
        fov_deg: float = 80.0,
        shield: ShieldConfig | Literal["auto"] | None = "auto",
        subgoal: SubgoalConfig | Literal["auto"] | None = "auto",
    ) -> DclpPlanner:
        """The built-in policy for a ``fov_deg`` scan (see :func:`default_policy_path`)."""
        return cls.load(default_policy_path(fov_deg), EnvConfig(fov_deg=fov_deg), shield, subgoal)

    @classmethod
    def load(
        cls,
        path: str | os.PathLike,
        config: EnvConfig,
        shield: ShieldConfig | Literal["auto"] | None = "auto",
        subgoal: SubgoalConfig | Literal["auto"] | None = "auto",
    ) -> DclpPlanner:
        """Load a policy saved by ``agninav planner train`` (SB3 zip)."""
        model = load_sac(path)
        warn_on_fov_mismatch(model, config.fov_deg, path)
        return cls(model, config, shield, subgoal)

    def command(self, obs: np.ndarray, footprint: np.ndarray, limits: np.ndarray) -> tuple[float, float]:
        action, _ = self.model.predict(obs[None], deterministic=True)
        return (float(action[0, 0]) + 1) / 2 * float(limits[0]), float(action[0, 1]) * float(limits[1])
