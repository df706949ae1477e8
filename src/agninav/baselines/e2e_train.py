"""Train the end-to-end baseline (:mod:`agninav.baselines.e2e`) by imitation with DAgger rounds.

The expert is the benchmark's upper bound as deployed: DRL-DCLP behind its shield, with its stall recoveries,
on the column-min scan of the rendered depth (``gt-depth-colmin``, privileged: it sees depth the learner does
not). Round 0 is behaviour cloning: the expert drives ``routes_per_round`` routes and every ``record_every``-th
step's image, state and expert command are kept. In round r >= 1 (DAgger, Ross et al. 2011) each step is driven
by the expert's command with probability ``beta ** r`` and otherwise by the learner of round r - 1, while the
expert, fed the same scans, labels every visited state; a trial ends as the benchmark's do (collision, goal,
timeout, stuck). After each round the learner is trained on all rounds' data so far, starting from its previous
weights (MSE on the command normalised by the limits). One body only (``robot``, DMR1 by default), in training
scenes: seeds below 2**31 (:data:`agninav.evaluate.routes.HELD_OUT_SEED_BASE`), so no trial scene is seen.

The run folder: ``data/round_R/trial_I.npz`` (images uint8, state, label; each written atomically),
``rounds/round_R/`` (the learner after round R), the latest learner as ``model.safetensors`` + ``config.yaml``,
``history.yaml`` (per round: trials, expert outcomes, samples, losses) and ``MODEL_CARD.md``; ``resume`` skips
the trials and rounds already on disk.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
import yaml
from torch.nn import functional as F
from tqdm import tqdm

from agninav.atomic import atomic_output, atomic_write_bytes
from agninav.baselines.e2e import (
    E2EConfig,
    E2ENet,
    E2EPlanner,
    i2s_encoder_net,
    image_tensor,
    load_e2e,
    save_e2e,
    state_vector,
)
from agninav.config import load_robot
from agninav.errors import ConfigError
from agninav.output import claim_output_dir, job_options

if TYPE_CHECKING:
    from agninav.config import RobotProfile
    from agninav.evaluate.closed_loop import TrialConfig
    from agninav.evaluate.routes import Route
    from agninav.planner.local import LocalPlanner
    from agninav.sim.scene import Scene

log = logging.getLogger(__name__)

TRAIN_SCENE_SEED_BASE = 1_000_000_000
"""Training scenes' seeds start here, below the trial scenes' 2**31."""
_LAYOUTS = ("room", "office", "lab", "corridor", "junction")
_SCENE_TRIES = 8
VAL_EVERY = 10
"""Every 10th trial of a round (index 9, 19, ...) is held out of training for the validation loss."""


@dataclass(frozen=True)
class E2ETrainArgs:
    """Options of ``agninav e2e train`` (generated into its options)."""

    out: str
    """Run folder."""
    robot: str = "dmr1"
    """The one robot profile (body, camera, limits) the policy is trained with."""
    encoder: str = "cnn"
    """The image encoder: "cnn" (trained with the policy), or an I2S model (a built-in name, "default" for the
    default model, or a model folder) whose backbone and SDT neck encode the image, frozen."""
    rounds: int = 4
    """Rounds of data collection and training: round 0 behaviour cloning, then DAgger."""
    routes_per_round: int = 40
    """Routes driven per round, each in a training scene of its own."""
    beta: float = 0.5
    """In round r a step is driven by the expert's command with probability beta ** r (else the learner's)."""
    record_every: int = 2
    """Keep every this many steps of a drive (neighbouring frames are nearly the same)."""
    max_steps: int = 400
    """Steps at 10 Hz before a drive times out."""
    epochs: int = 6
    """Passes over all data so far after each round."""
    batch_size: int = 64
    """Samples per optimiser step."""
    lr: float = 1e-3
    """Adam learning rate."""
    seed: int = 0
    """Seed of the routes, the mixing draws, the initial weights and the batch order."""
    workers: int = 2
    """Drives collected at once (processes)."""
    resume: bool = False
    """Continue the run in ``out`` (the same options, but ``workers`` may differ and ``rounds`` grow: a run can be
    taken further)."""
    overwrite: bool = False
    """Replace whatever ``out`` holds."""

    def __post_init__(self) -> None:
        for name in ("rounds", "routes_per_round", "record_every", "max_steps", "epochs", "batch_size", "workers"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} = {getattr(self, name)}: must be >= 1")
        if not (0.0 <= self.beta <= 1.0 and self.lr > 0):
            raise ConfigError(f"beta = {self.beta}, lr = {self.lr}: beta must be in [0, 1] and lr > 0")


class DaggerDriver:
    """Drives a trial with the expert's or the learner's command and records the expert's for every kept step.

    ``learner`` None: the expert drives every step (round 0). The expert is a deployed planner
    (:class:`agninav.planner.local.LocalPlanner`) fed the trial's scans; it is told every command executed
    (through ``velocity``), so its memory follows the robot whoever drives.
    """

    def __init__(
        self, expert: LocalPlanner, learner: E2EPlanner | None, beta: float, rng: np.random.Generator, every: int
    ) -> None:
        self.expert, self.learner, self.beta, self.rng, self.every = expert, learner, beta, rng, every
        self.images: list[np.ndarray] = []
        self.states: list[np.ndarray] = []
        self.labels: list[np.ndarray] = []
        self._rgb: np.ndarray | None = None
        self._step = 0

    def reset(self) -> None:
        self.expert.reset()
        if self.learner is not None:
            self.learner.reset()
        self._rgb, self._step = None, 0

    def see(self, rgb: np.ndarray) -> None:
        self._rgb = rgb
        if self.learner is not None:
            self.learner.see(rgb)

    def act(self, scan, goal, velocity, footprint, limits) -> tuple[float, float]:
        command = self.expert.act(scan, goal, velocity, footprint, limits)
        if self._rgb is not None and self._step % self.every == 0:
            self.images.append(self._rgb)
            self.states.append(state_vector(goal, velocity, limits))
            self.labels.append(np.array([command[0] / limits[0], command[1] / limits[1]], np.float32))
        self._step += 1
        if self.learner is None or self.rng.random() < self.beta:
            return command
        return self.learner.act(scan, goal, velocity, footprint, limits)


def training_route(profile: RobotProfile, trial_config: TrialConfig, seed: int, index: int) -> tuple[Route, Scene]:
    """(route, scene) number ``index`` of the training routes of ``seed``: the first of a few training scenes
    from ``TRAIN_SCENE_SEED_BASE + (seed * 100_003 + index) * 8`` up that has a route for the robot."""
    from agninav.evaluate.closed_loop import trial_camera
    from agninav.evaluate.routes import plan_route
    from agninav.scan import floor_blind_range
    from agninav.sim.collision import CollisionWorld
    from agninav.sim.generate import generate_scene

    blind = min(floor_blind_range(trial_camera(profile, trial_config)), 5.0)
    for attempt in range(_SCENE_TRIES):
        scene_seed = TRAIN_SCENE_SEED_BASE + (seed * 100_003 + index) * _SCENE_TRIES + attempt
        layout = _LAYOUTS[(index + attempt) % len(_LAYOUTS)]
        scene = generate_scene(scene_seed, layout, scene_id=f"e2e{index:04d}-{layout}")
        rng = np.random.default_rng([seed, index, attempt])
        route = plan_route(scene, CollisionWorld(scene), profile.embodiment, rng, index, blind)
        if route is not None:
            return route, scene
    raise ConfigError(f"robot {profile.name}: no route in {_SCENE_TRIES} training scenes for route {index}")


def collect_drive(args: E2ETrainArgs, index: int, beta: float, learner: str | None) -> dict:
    """Drive training route ``index`` (:func:`training_route`), each step with the expert's command with
    probability ``beta`` and else with the policy in folder ``learner`` (None: the expert alone), and return what
    was recorded: images (N, H, W, 3) uint8, state (N, 5), label (N, 2) float32, the outcome and the steps."""
    from agninav.evaluate.benchmark import BenchmarkConfig, method_planner, trial_renderer
    from agninav.evaluate.closed_loop import TrialConfig, run_trial
    from agninav.evaluate.sensing import GroundTruthColumnMin

    torch.set_num_threads(1)
    profile = load_robot(args.robot)
    trial = TrialConfig(max_steps=args.max_steps)
    route, scene = training_route(profile, trial, args.seed, index)
    expert_config = BenchmarkConfig(out="", robots=(args.robot,), methods=("gt-depth-colmin",))
    expert = method_planner("gt-depth-colmin", profile, expert_config, trial)
    rng = np.random.default_rng([args.seed, index, 7])
    driver = DaggerDriver(expert, E2EPlanner(load_e2e(learner)) if learner else None, beta, rng, args.record_every)
    result = run_trial(
        profile, route, scene, trial_renderer(trial.image_size), GroundTruthColumnMin(), driver, method="e2e-dagger",
        config=trial, seed=args.seed + index,
    )  # fmt: skip
    return {
        "images": np.stack(driver.images) if driver.images else np.zeros((0, *trial.image_size[::-1], 3), np.uint8),
        "state": np.array(driver.states, np.float32).reshape(-1, 5),
        "label": np.array(driver.labels, np.float32).reshape(-1, 2),
        "outcome": result.outcome,
        "steps": result.steps,
    }


def _collect_to_file(task: tuple[E2ETrainArgs, int, float, str | None, str]) -> dict:
    args, index, beta, learner, path = task
    drive = collect_drive(args, index, beta, learner)
    with atomic_output(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, **drive)
    return {"outcome": drive["outcome"], "steps": int(drive["steps"]), "samples": len(drive["label"])}


def _init_worker() -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent alone answers Ctrl-C
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("MUJOCO_GL", "egl")


def _collect_round(args: E2ETrainArgs, run: Path, round_index: int, learner: str | None, progress: bool) -> list:
    folder = run / "data" / f"round_{round_index}"
    folder.mkdir(parents=True, exist_ok=True)
    todo = [
        (
            args,
            round_index * args.routes_per_round + i,
            args.beta**round_index,
            learner,
            str(folder / f"trial_{i:03d}.npz"),
        )
        for i in range(args.routes_per_round)
        if not (folder / f"trial_{i:03d}.npz").is_file()
    ]
    done = args.routes_per_round - len(todo)
    bar = tqdm(total=args.routes_per_round, initial=done, desc=f"round {round_index}: drives", disable=not progress)
    summaries = []
    if args.workers == 1:
        for task in todo:
            summaries.append(_collect_to_file(task))
            bar.update()
    else:
        import multiprocessing

        with multiprocessing.get_context("spawn").Pool(args.workers, initializer=_init_worker) as pool:
            for summary in pool.imap_unordered(_collect_to_file, todo):
                summaries.append(summary)
                bar.update()
    bar.close()
    return summaries


def new_policy(args: E2ETrainArgs, robot: str) -> E2ENet:
    """The untrained policy of ``args``: the CNN encoder, or the frozen backbone and neck of the I2S model
    ``args.encoder``, whose 9 x 12 patch features (168 x 126 images) are averaged to 3 x 4 cells."""
    if args.encoder == "cnn":
        return E2ENet(E2EConfig(trained_on=robot))
    from agninav.perception.predict import DEFAULT_MODEL, default_model_path

    name = DEFAULT_MODEL if args.encoder == "default" else args.encoder
    path = default_model_path(name) if not Path(name).exists() else Path(name)
    return i2s_encoder_net(E2EConfig(trained_on=robot, encoder="i2s", pool=(3, 4), i2s_model=name), path)


def features_file(drive: Path) -> Path:
    """Where the frozen encoder's features of a recorded drive are kept: ``trial_I.features.npy`` beside it."""
    return drive.with_suffix(".features.npy")


def cache_features(model: E2ENet, files: list[Path], progress: bool = False, batch_size: int = 64) -> None:
    """Write the frozen encoder's features (float16) of every recorded drive in ``files`` that has none yet
    (each atomically): a frozen encoder sees each image once, not once per epoch."""
    todo = [f for f in files if not features_file(f).is_file()]
    for drive in tqdm(todo, desc="encoding drives", disable=not progress or not todo, leave=False):
        images = np.load(drive)["images"]
        with torch.inference_mode():
            if len(images):
                parts = [
                    model.features(image_tensor(images[s : s + batch_size])) for s in range(0, len(images), batch_size)
                ]
                features = torch.cat(parts).numpy()
            else:  # a drive that ended before its first frame: no rows, but the feature map's shape
                features = model.features(image_tensor(np.zeros((1, *images.shape[1:]), np.uint8))).numpy()[:0]
        with atomic_output(features_file(drive)) as tmp, open(tmp, "wb") as f:
            np.save(f, features.astype(np.float16))


def load_drives(files: list[Path], features: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(images, state, label) of the recorded drives in ``files``, concatenated; with ``features`` the frozen
    encoder's cached features (:func:`cache_features`) in place of the images."""
    parts = [np.load(f) for f in files]
    inputs = [np.load(features_file(f)) for f in files] if features else [p["images"] for p in parts]
    return np.concatenate(inputs), *(np.concatenate([p[key] for p in parts]) for key in ("state", "label"))


def fit(
    model: E2ENet,
    data: tuple[np.ndarray, np.ndarray, np.ndarray],
    *,
    epochs: int,
    batch_size: int,
    lr: float,
    seed: int,
    progress: bool = False,
) -> list[float]:
    """Train ``model`` in place on (images, state, label) with MSE on the normalised command; the mean training
    loss of each epoch. A policy with a frozen encoder takes its features (:func:`load_drives`) for the images."""
    images, state, label = data
    generator = torch.Generator().manual_seed(seed)
    optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    state_t, label_t = torch.from_numpy(state), torch.from_numpy(label)
    losses = []
    model.train()
    for _ in tqdm(range(epochs), desc="epochs", disable=not progress, leave=False):
        order = torch.randperm(len(label), generator=generator)
        total = 0.0
        for start in range(0, len(order), batch_size):
            batch = order[start : start + batch_size]
            loss = F.mse_loss(_command(model, images[batch.numpy()], state_t[batch]), label_t[batch])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total += float(loss.detach()) * len(batch)
        losses.append(total / max(1, len(order)))
    model.eval()
    return losses


def _command(model: E2ENet, inputs: np.ndarray, state: torch.Tensor) -> torch.Tensor:
    """The normalised command for a batch of images, or of cached features if the encoder is frozen."""
    if model.frozen_encoder:
        return model.policy(torch.from_numpy(inputs), state)
    return model(image_tensor(inputs), state)


def mse(model: E2ENet, data: tuple[np.ndarray, np.ndarray, np.ndarray], batch_size: int = 256) -> float:
    """Mean squared error of ``model`` on (images, state, label); NaN for no samples."""
    images, state, label = data
    if not len(label):
        return math.nan
    total = 0.0
    with torch.inference_mode():
        for start in range(0, len(label), batch_size):
            s = slice(start, start + batch_size)
            out = _command(model, images[s], torch.from_numpy(state[s]))
            total += float(F.mse_loss(out, torch.from_numpy(label[s]), reduction="sum")) / 2
    return total / len(label)


def train_e2e(args: E2ETrainArgs, progress: bool = True) -> Path:
    """Run the DAgger rounds of ``args`` into ``args.out`` (module doc); returns the run folder."""
    run = Path(args.out)
    claim_output_dir(run, "e2e train", job_options(args), resume=args.resume, overwrite=args.overwrite,
                     volatile=("workers", "rounds"))  # fmt: skip
    profile = load_robot(args.robot)
    history_file = run / "history.yaml"
    history = yaml.safe_load(history_file.read_text()) if history_file.is_file() else []
    torch.manual_seed(args.seed)
    model = new_policy(args, profile.name)
    if len(history) > args.rounds:
        raise ConfigError(f"rounds = {args.rounds}: {run} has {len(history)} rounds already; give at least that many")
    for r in range(args.rounds):
        checkpoint = run / "rounds" / f"round_{r}"
        if (checkpoint / "model.safetensors").is_file():
            model = load_e2e(checkpoint)
            continue
        learner = str(run / "rounds" / f"round_{r - 1}") if r else None
        _collect_round(args, run, r, learner, progress)
        files = sorted((run / "data").glob("round_*/trial_*.npz"))
        if model.frozen_encoder:
            cache_features(model, files, progress)
        val_files = [f for f in files if int(f.stem.split("_")[1]) % VAL_EVERY == VAL_EVERY - 1]
        train_files = [f for f in files if f not in val_files]
        train_data = load_drives(train_files, model.frozen_encoder)
        val_data = load_drives(val_files, model.frozen_encoder) if val_files else None
        round_files = [f for f in files if f.parent.name == f"round_{r}"]
        outcomes = [str(np.load(f)["outcome"]) for f in round_files]
        losses = fit(model, train_data, epochs=args.epochs, batch_size=args.batch_size, lr=args.lr,
                     seed=args.seed * 1000 + r, progress=progress)  # fmt: skip
        save_e2e(model, checkpoint)
        history.append(
            {
                "round": r,
                "driven_by_expert": float(args.beta**r),
                "trials": len(round_files),
                "outcomes": {o: outcomes.count(o) for o in sorted(set(outcomes))},
                "samples": len(train_data[2]),
                "train_loss": [round(v, 5) for v in losses],
                "val_loss": round(mse(model, val_data), 5) if val_data is not None else None,
            }
        )
        atomic_write_bytes(history_file, yaml.safe_dump(history, sort_keys=False).encode())
        log.info("round %d: %s", r, history[-1] | {"train_loss": losses[-1]})
    save_e2e(model, run)
    atomic_write_bytes(run / "MODEL_CARD.md", model_card(args, history, model.config).encode())
    return run


def model_card(args: E2ETrainArgs, history: list[dict], config: E2EConfig) -> str:
    """The card of a trained E2E policy (its network ``config``): how it was made and its training figures."""
    options = " ".join(
        f"--{k.replace('_', '-')} {v}"
        for k, v in asdict(replace(args, out="RUN")).items()
        if k not in ("resume", "overwrite", "out", "workers")
    )
    rows = "\n".join(
        f"| {h['round']} | {h['driven_by_expert']:.2f} | {h['trials']} | "
        f"{', '.join(f'{k} {v}' for k, v in h['outcomes'].items())} | {h['samples']} | "
        f"{h['train_loss'][0]:.4f} -> {h['train_loss'][-1]:.4f} | {'-' if h['val_loss'] is None else h['val_loss']} |"
        for h in history
    )
    encoder_text = (
        "a CNN trained with the policy"
        if config.encoder == "cnn"
        else f"the backbone and SDT neck of the I2S model `{config.i2s_model}`, frozen"
    )
    return f"""# E2E policy trained on {args.robot}

The end-to-end baseline of `agninav benchmark --methods e2e` (`agninav.baselines.e2e`): RGB image, goal and
velocity to (v, w), trained by imitation of DRL-DCLP on the rendered depth's column-min scan (the benchmark's
`gt-depth-colmin`) with DAgger rounds in the MuJoCo closed loop, on {args.robot} only, in training scenes
(seeds below 2**31). No c_e input: deployed on another robot it only scales its normalised command by that
robot's limits.

Image encoder: {encoder_text}.

Made with: `agninav e2e train --out RUN {options}`.

| round | driven by the expert | drives | outcomes | samples so far | training loss, first -> last epoch | val loss |
|---|---|---|---|---|---|---|
{rows}

Losses: mean squared error of the command normalised by the limits (v / v_max, w / w_max); validation: every
{VAL_EVERY}th drive of every round, not trained on. Closed-loop figures: docs/benchmark.md.
"""
