"""Training DRL-DCLP with SAC (stable-baselines3) on the batched 2D world, with a curriculum.

Reads top to bottom: options, run folder, environment, model, the callback that evaluates, advances the
curriculum, logs and checkpoints, then the training loop. A run folder holds ``args.json``, ``policy.zip``
(the latest checkpoint, SB3's format), ``curriculum.json`` and TensorBoard logs under ``tb/``;
``--resume`` continues from them (the replay buffer is not saved: it refills after a resume). With
``keep_every`` copies of the checkpoint stay under ``checkpoints/policy_<steps>.zip``: checkpoints of one run can
differ by several points of success, so the one to deploy is best chosen on a validation set (docs/planner.md).

TensorBoard metrics: ``eval/success``, ``eval/collision`` (deterministic policy on the current stage's
fixed episodes), ``curriculum/stage``, ``charts/steps_per_second``, plus SB3's ``train/*`` losses.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback
from tqdm import tqdm

from agninav.atomic import atomic_output, atomic_write_bytes
from agninav.errors import ConfigError
from agninav.output import claim_output_dir, job_options
from agninav.planner.dclp import SB3BatchedEnv, load_sac, make_sac
from agninav.planner.env import BatchedNavEnv, EnvConfig
from agninav.planner.evaluate import fixed_episodes, run, sac_actions
from agninav.planner.memory import MEMORY_ANGLES
from agninav.planner.sampling import Curriculum

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PolicyTrainArgs:
    """Options of ``agninav planner train`` (its options are generated from these fields and their docstrings).

    The fields named as in :class:`agninav.planner.env.EnvConfig` (``fov_deg``, ``low_lying``, ``doorway_share``,
    ``table_share``, ``shield``, ``shield_backup``, ``shield_seen_only``, ``near_miss_m``, ``near_miss_reward``)
    are the training world's and mean what they mean there.
    """

    out: str
    """Run folder."""
    steps: int = 300_000
    """Total environment steps, over all parallel environments."""
    seed: int = 0
    """Seed of the policy's initialisation, the worlds and the evaluation episodes."""
    n_envs: int = 8
    """Parallel environments."""
    fov_deg: float = 80.0
    low_lying: bool = False
    doorway_share: float = 0.0
    table_share: float = 0.0
    standard_first: bool = False
    """With ``low_lying``, ``doorway_share`` or ``table_share``: train in the standard worlds through the
    curriculum first, then, once its last stage passes, in the world with those obstacles for the remaining
    steps (one more stage: :attr:`agninav.planner.sampling.Curriculum.standard_first`). From scratch the deployed
    world's first stage can hold a run for long (docs/planner.md)."""
    shield: bool = False
    shield_backup: bool = False
    shield_seen_only: str = "never"
    near_miss_m: float = 0.0
    near_miss_reward: float = -0.2
    eval_every: int = 20_000
    """Steps between evaluations; each one writes the checkpoint ``policy.zip``."""
    eval_per_cell: int = 4
    """Fixed evaluation episodes per (size group, difficulty) cell of the current curriculum stage."""
    keep_every: int = 0
    """Also keep the checkpoint every this many steps as ``checkpoints/policy_<steps>.zip`` (taken at the first
    evaluation at or past each multiple), to choose among on a validation set (``agninav planner evaluate
    --policy RUN/checkpoints/*.zip --seed S``); 0 keeps only the latest."""
    resume: bool = False
    """Continue the run in ``out``, whose job record must hold these options but ``steps``, which may be raised
    (:mod:`agninav.output`)."""
    overwrite: bool = False
    """Replace whatever ``out`` holds."""
    init_from: str = ""
    """Start from another run's policy.zip (e.g. one trained with another ``fov_deg``: the scan bins' angles are
    replaced by this run's), with a fresh replay buffer and curriculum."""


class _Progress(BaseCallback):
    """Progress bar, periodic evaluation with curriculum advancement, TensorBoard scalars, checkpoints."""

    def __init__(
        self,
        args: PolicyTrainArgs,
        run_dir: Path,
        env: BatchedNavEnv,
        curriculum: Curriculum,
        deployed: EnvConfig,
        progress: bool = True,
    ) -> None:
        super().__init__()
        self.args, self.run_dir, self.env, self.curriculum = args, run_dir, env, curriculum
        self.progress = progress
        self.deployed = deployed
        self.bar = None
        self.next_eval = self.next_keep = 0
        self.started = time.perf_counter()
        self.start_steps = 0

    def _on_training_start(self) -> None:
        self.start_steps = self.num_timesteps
        self.next_eval = self.num_timesteps + self.args.eval_every
        if self.args.keep_every:
            self.next_keep = self._next_multiple_of_keep_every()
        self.bar = tqdm(
            total=self.args.steps, initial=self.num_timesteps, desc="planner", unit="step", disable=not self.progress
        )

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)
        if self.num_timesteps >= self.next_eval:
            self.next_eval += self.args.eval_every
            self.evaluate_and_save()
        return True

    def evaluate_and_save(self) -> None:
        c = self.curriculum
        episodes = fixed_episodes(
            self.args.eval_per_cell, seed=1000 + c.stage, max_group=c.max_group, max_difficulty=c.max_difficulty
        )
        result = run(sac_actions(self.model), episodes, self.env.config)
        success, collision = result.rate("success"), result.rate("collision")
        self.logger.record("eval/success", success)
        self.logger.record("eval/collision", collision)
        self.logger.record("curriculum/stage", c.stage)
        rate = (self.num_timesteps - self.start_steps) / (time.perf_counter() - self.started)
        self.logger.record("charts/steps_per_second", rate)
        advanced = c.update(success)
        # Episodes under way keep their worlds; those that start from now on get the deployed world's obstacles.
        entered_deployed = c.deployed_world and self.env.config is not self.deployed
        if entered_deployed:
            self.env.config = self.deployed
        self.bar.set_postfix(stage=c.stage, success=f"{success:.2f}", collision=f"{collision:.2f}")
        log.info(
            "step %d: stage %d success %.2f collision %.2f%s",
            self.num_timesteps,
            c.stage,
            success,
            collision,
            (" -> next stage" if advanced else "") + (" (deployed world)" if entered_deployed else ""),
        )
        save_checkpoint(self.model, self.run_dir, c)
        if self.args.keep_every and self.num_timesteps >= self.next_keep:
            self.next_keep = self._next_multiple_of_keep_every()
            kept = self.run_dir / "checkpoints" / f"policy_{self.num_timesteps}.zip"
            kept.parent.mkdir(exist_ok=True)
            atomic_write_bytes(kept, (self.run_dir / "policy.zip").read_bytes())

    def _next_multiple_of_keep_every(self) -> int:
        return (self.num_timesteps // self.args.keep_every + 1) * self.args.keep_every

    def _on_training_end(self) -> None:
        self.bar.close()


def save_checkpoint(model: SAC, run_dir: Path, curriculum: Curriculum) -> None:
    """Write ``policy.zip`` and ``curriculum.json`` atomically."""
    with atomic_output(run_dir / "policy.zip") as tmp:
        model.save(tmp.with_suffix(".zip"))
        tmp.with_suffix(".zip").replace(tmp)
    state = {"stage": curriculum.stage, "history": curriculum.history, "num_timesteps": model.num_timesteps}
    atomic_write_bytes(run_dir / "curriculum.json", json.dumps(state).encode())


def set_scan_angles(model: SAC, config: EnvConfig) -> None:
    """Point every DRL-DCLP extractor of ``model`` at the bin angles of ``config``'s field of view."""
    angles = torch.as_tensor(np.concatenate([config.bin_angles(), MEMORY_ANGLES]), dtype=torch.float32)
    for policy in (model.actor, model.critic, model.critic_target):
        extractor = policy.features_extractor
        extractor.sin_a.copy_(torch.sin(angles))
        extractor.cos_a.copy_(torch.cos(angles))


def train(args: PolicyTrainArgs, *, progress: bool = True) -> Path:
    """Train (or resume) a DRL-DCLP policy; returns the run folder. ``progress``: show a progress bar."""
    if args.standard_first and not (args.low_lying or args.doorway_share or args.table_share):
        raise ConfigError(
            "standard_first: give low_lying, doorway_share or table_share (the deployed world's extra obstacles)"
        )
    if args.keep_every < 0:
        raise ConfigError(f"keep_every = {args.keep_every}: give a step count >= 0 (0 keeps only the latest)")
    for name in ("steps", "n_envs", "eval_every", "eval_per_cell"):
        if getattr(args, name) < 1:
            raise ConfigError(f"{name} = {getattr(args, name)}: must be >= 1")
    if args.init_from and not Path(args.init_from).is_file():
        raise ConfigError(f"init_from = {args.init_from!r}: no such policy file")
    run_dir = Path(args.out)
    deployed = EnvConfig(
        fov_deg=args.fov_deg,
        low_lying=args.low_lying,
        doorway_share=args.doorway_share,
        table_share=args.table_share,
        shield=args.shield,
        shield_backup=args.shield_backup,
        shield_seen_only=args.shield_seen_only,
        near_miss_m=args.near_miss_m,
        near_miss_reward=args.near_miss_reward,
    )
    standard = replace(deployed, low_lying=False, doorway_share=0.0, table_share=0.0)
    curriculum = Curriculum(standard_first=args.standard_first)
    job = job_options(args)
    # steps only says where to stop: a resumed run may go further than it first meant to
    claim_output_dir(
        run_dir, "planner train", job, resume=args.resume, overwrite=args.overwrite, volatile=("steps", "keep_every")
    )
    if args.resume:
        state = json.loads((run_dir / "curriculum.json").read_text())
        curriculum.stage, curriculum.history = state["stage"], [tuple(h) for h in state["history"]]
    else:
        atomic_write_bytes(run_dir / "args.json", json.dumps(asdict(args), indent=1).encode())
    config = deployed if curriculum.deployed_world else standard
    env = BatchedNavEnv(args.n_envs, config, seed=args.seed, curriculum=curriculum)
    vec = SB3BatchedEnv(env)
    if args.resume:
        model = load_sac(run_dir / "policy.zip", env=vec, tensorboard_log=str(run_dir / "tb"))
    elif args.init_from:
        model = load_sac(args.init_from, env=vec, tensorboard_log=str(run_dir / "tb"))
        set_scan_angles(model, config)
        model.num_timesteps = 0
    else:
        model = make_sac(vec, config, seed=args.seed, tensorboard_log=str(run_dir / "tb"))
    callback = _Progress(args, run_dir, env, curriculum, deployed, progress)
    remaining = max(0, args.steps - model.num_timesteps)
    model.learn(total_timesteps=remaining, callback=callback, reset_num_timesteps=not args.resume, tb_log_name="sac")
    save_checkpoint(model, run_dir, curriculum)
    return run_dir
