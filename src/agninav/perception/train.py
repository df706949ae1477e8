"""Training I2S: ``agninav train --data DIR --preset tiny-geo --epochs E --out RUN``.

Reads top to bottom: options, losses, the curriculum weights, checkpoints, then the loop. A run folder
holds ``job.yaml`` (the options, which ``--resume`` must repeat: :mod:`agninav.output`), ``config.yaml``
(the network), ``train.yaml`` (all options, as the built-in models ship them), ``model.safetensors`` (the
latest weights), ``optimizer.safetensors`` + ``state.yaml`` (for ``--resume``), ``history.yaml`` (one line of
metrics per epoch) and TensorBoard logs under ``tb/``. Every file is written atomically, once per epoch;
a resumed run starts at the next epoch and, as samples depend only on (seed, epoch, index), repeats the
uninterrupted run exactly. Checkpoints are safetensors and YAML only: nothing is unpickled.

Losses (masked to supervised columns; unknown columns count nowhere): focal loss on validity (alpha 0.25,
gamma 2), smooth-L1 on z and x for obstacle columns, L1 on log depth for the auxiliary head. With
``height_weight`` w > 1, the columns whose label depends on H_max within the sample (state or range differ
between its heights: the overhangs a short robot passes under) weigh w times an ordinary column in the
validity and regression means: they are ~10 % of all columns (FACTS) and carry the conditioning. A multi-frame
model adds the sweep loss (weight ``sweep_weight``): cross-entropy of its plane sweep's scores, pooled to the
auxiliary depth grid, against the plane nearest the true depth, where motion says anything; it teaches the
matching features what a match is, which the scan losses alone teach slowly. The
``progressive`` curriculum moves the weights from depth (w_d 1, w_s 0.1) to scan (w_d 0.1, w_s 1) with a
smooth step centred at half the epochs; ``static`` keeps w_d 0.5, w_s 1.0; ``scan-only`` w_d 0.

Distributed: under ``torchrun`` (WORLD_SIZE > 1) the model is wrapped in DistributedDataParallel (gloo
on CPU, nccl on GPU), each rank takes its share of every epoch, and rank 0 writes the checkpoints.
"""

from __future__ import annotations

import logging
import math
import os
import time
from dataclasses import asdict, dataclass, replace
from functools import partial
from pathlib import Path

import torch
import yaml
from torch.nn import functional as F
from tqdm import tqdm

from agninav.atomic import atomic_write_bytes
from agninav.config import from_dict, load_yaml
from agninav.errors import ConfigError
from agninav.output import claim_output_dir, job_options
from agninav.perception.checkpoint import load_grown_state, load_model_state, model_files, save_model
from agninav.perception.config import INPUT_CANVASES, I2SConfig, preset
from agninav.perception.data import HeightSampler, ScanSamples
from agninav.perception.device import check_device_name, torch_device
from agninav.perception.model import I2S, DepthNet, build_model

log = logging.getLogger(__name__)

CURRICULA = ("progressive", "static", "scan-only")
PRECISIONS = ("auto", "fp32", "bf16")


@dataclass(frozen=True)
class TrainArgs:
    """Options of ``agninav train``."""

    data: str
    """Dataset folder (docs/dataset.md); its train split is trained on, its val split validates."""
    out: str
    """Run folder."""
    preset: str = ""
    """Network preset (:data:`agninav.perception.config.PRESETS`): tiny-geo (the CPU model), tiny-geo-motion
    (multi-frame: motion stereo over earlier frames, needs drives from ``agninav synth --sequence-length``), tiny,
    small (the paper's DINOv2-S), tiny-depth and small-depth (the monocular depth baselines); empty: tiny-geo, or
    with ``init_from`` the initial model's configuration."""
    config_file: str = ""
    """A YAML :class:`I2SConfig` to train instead of a preset (a run's ``config.yaml`` has this form)."""
    epochs: int = 10
    """Passes over the train split."""
    batch_size: int = 32
    """Frames per batch and process."""
    seed: int = 0
    """Seed of the initialisation, the H_max draws and the batch order."""
    curriculum: str = "progressive"
    """Loss schedule: progressive (depth first, then the scan: the paper's), static (fixed weights: the
    ablation) or scan-only (no depth stage: the ablation)."""
    backbone_lr: float = 1e-4
    """AdamW learning rate of the backbone."""
    head_lr: float = 5e-4
    """AdamW learning rate of the heads."""
    weight_decay: float = 0.05
    """AdamW weight decay."""
    heights: str = "auto"
    """H_max per sample: auto (the bins' edges for a height-bin head, pairs otherwise), pair, or fixed (the
    single-height ablation, at ``fixed_h_max``)."""
    fixed_h_max: float = 0.60
    """H_max of ``heights`` fixed, metres."""
    labels: str = "colmin"
    """Label rule: colmin (the paper) or centerrow (the label ablation)."""
    height_weight: float = 1.0
    """Weight of the columns whose label depends on H_max (overhangs) in the scan losses; 1: every column alike
    (the module doc)."""
    sweep_weight: float = 0.2
    """Multi-frame models: weight of the plane sweep's depth loss (the module doc); 0: none."""
    limit_frames: int = 0
    """Use only the first N frames of each split (0: all)."""
    workers: int = 0
    """Data-loading processes (0: in the training process)."""
    resume: bool = False
    """Continue the run in ``out``, whose job record must hold these options (:mod:`agninav.output`)."""
    overwrite: bool = False
    """Replace whatever ``out`` holds."""
    init_from: str = ""
    """Start from the weights and configuration of a trained model (a run folder, a model directory, or
    default: the built-in model), with a fresh optimizer and learning-rate schedule, e.g. to go on training on
    more data. With a ``preset`` or ``config_file`` of the same family the model is grown into it
    (:func:`agninav.perception.checkpoint.load_grown_state`: more height bins above its top one, motion
    stereo)."""
    input_canvas: str = ""
    """How pitched frames are levelled for the network (:attr:`I2SConfig.input_canvas`): onto the camera's own
    intrinsics (camera: the built-in model) or a canvas whose rows hold most measured rays (measured-rays);
    empty: the preset's, config file's or initial model's (docs/perception.md). It changes no weight, so a model
    may be fine-tuned onto another."""
    precision: str = "auto"
    """fp32, or bf16 (autocast to bfloat16; the weights stay fp32); auto: bf16 on a CUDA device that supports
    it, else fp32."""
    max_shard_mb: float = 0.0
    """Split ``model.safetensors`` into shards of at most this many MB (0: one file), for stores with a file size
    limit (:func:`agninav.perception.checkpoint.save_model`)."""
    device: str = "auto"
    """Where to train: ``auto`` (the first CUDA device when there is one, else the CPU), ``cpu``, ``cuda`` or
    ``cuda:N``; with torchrun on CUDA each process takes its LOCAL_RANK's device. A resumed run may change it."""

    def __post_init__(self) -> None:
        if self.resume and self.init_from:
            raise ConfigError("resume and init_from exclude each other: a resumed run keeps its own weights")
        check_device_name(self.device)
        if self.input_canvas and self.input_canvas not in INPUT_CANVASES:
            raise ConfigError(f"input_canvas = {self.input_canvas!r}: must be one of {INPUT_CANVASES}")
        if self.precision not in PRECISIONS:
            raise ConfigError(f"precision = {self.precision!r}: must be one of {PRECISIONS}")
        if not self.max_shard_mb >= 0:
            raise ConfigError(f"max_shard_mb = {self.max_shard_mb}: must be >= 0")
        if self.curriculum not in CURRICULA:
            raise ConfigError(f"curriculum = {self.curriculum!r}: must be one of {CURRICULA}")
        if self.labels not in ("colmin", "centerrow"):
            raise ConfigError(f"labels = {self.labels!r}: must be colmin or centerrow")
        if self.heights not in ("auto", "pair", "fixed"):
            raise ConfigError(f"heights = {self.heights!r}: must be auto, pair or fixed")
        if not self.sweep_weight >= 0.0:
            raise ConfigError(f"sweep_weight = {self.sweep_weight}: must be >= 0")
        if not self.height_weight >= 1.0:
            raise ConfigError(f"height_weight = {self.height_weight}: must be >= 1")
        if self.epochs < 1 or self.batch_size < 1:
            raise ConfigError(f"epochs = {self.epochs}, batch_size = {self.batch_size}: must be >= 1")


def focal_loss(logit: torch.Tensor, target: torch.Tensor, weight: torch.Tensor, alpha=0.25, gamma=2.0):
    """Weighted mean binary focal loss (Lin et al. 2017); ``weight`` 0 leaves an entry out."""
    p = torch.sigmoid(logit)
    ce = F.binary_cross_entropy_with_logits(logit, target, reduction="none")
    p_t = p * target + (1 - p) * (1 - target)
    a_t = alpha * target + (1 - alpha) * (1 - target)
    return (a_t * (1 - p_t) ** gamma * ce * weight).sum() / weight.sum().clamp(min=1e-6)


def height_dependent(batch: dict[str, torch.Tensor], tolerance_m: float = 0.25) -> torch.Tensor:
    """(B, 1, W_s) bool: columns supervised at every height of the sample whose label differs between heights.

    Differs: an obstacle at one H_max and free at another, or an obstacle at all of them whose forward range z
    spans more than ``tolerance_m`` (the FN tolerance of the evaluation): a table top in front of a wall.
    """
    supervised = batch["supervised"].amin(1, keepdim=True) > 0
    validity = batch["validity"]
    state_changes = validity.amax(1, keepdim=True) != validity.amin(1, keepdim=True)
    obstacle = validity > 0
    z_far = torch.where(obstacle, batch["z"], -torch.inf).amax(1, keepdim=True)
    z_near = torch.where(obstacle, batch["z"], torch.inf).amin(1, keepdim=True)
    range_changes = obstacle.all(1, keepdim=True) & (z_far - z_near > tolerance_m)
    return supervised & (state_changes | range_changes)


def scan_losses(
    out: dict[str, torch.Tensor], batch: dict[str, torch.Tensor], height_weight: float = 1.0
) -> dict[str, torch.Tensor]:
    """Validity, regression and depth losses of one batch; ``height_weight`` see the module docstring."""
    weight = batch["supervised"]
    if height_weight != 1.0:
        weight = weight * (1.0 + (height_weight - 1.0) * height_dependent(batch).float())
    obstacle = batch["validity"] * weight
    regression = (
        (F.smooth_l1_loss(out["z"], batch["z"], reduction="none", beta=0.1) * obstacle).sum()
        + (F.smooth_l1_loss(out["x"], batch["x"], reduction="none", beta=0.1) * obstacle).sum()
    ) / obstacle.sum().clamp(min=1e-6)
    depth_mask = batch["depth_mask"]
    depth = (torch.abs(out["depth"] - batch["depth"]) * depth_mask).sum() / depth_mask.sum().clamp(min=1)
    return {"validity": focal_loss(out["logit"], batch["validity"], weight), "regression": regression, "depth": depth}


def sweep_loss(out: dict[str, torch.Tensor], batch: dict[str, torch.Tensor], depths: torch.Tensor) -> torch.Tensor:
    """Cross-entropy of the plane sweep's scores against the true depth's nearest plane (``depths``, metres), over
    the auxiliary depth grid's cells with a measurement in the sweep's range that motion covers; 0 without it."""
    logits = out.get("sweep_logits")
    if logits is None:
        return batch["depth"].new_zeros(())
    size = batch["depth"].shape[-2:]
    pooled = F.adaptive_avg_pool2d(logits, size)
    covered = F.adaptive_avg_pool2d((logits != 0).float(), size).amax(1) > 0.5
    depth = batch["depth"].exp()
    target = (1.0 / depth[:, None] - 1.0 / depths.view(1, -1, 1, 1)).abs().argmin(1)
    mask = batch["depth_mask"] * covered * (depth >= depths.min()) * (depth <= depths.max())
    ce = F.cross_entropy(pooled, target, reduction="none")
    return (ce * mask).sum() / mask.sum().clamp(min=1)


def depth_losses(out: dict[str, torch.Tensor], batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The depth baselines' loss: L1 on log depth over pixels with a measurement."""
    mask = batch["depth_mask"]
    return {"depth": (torch.abs(out["log_depth"] - batch["depth"]) * mask).sum() / mask.sum().clamp(min=1)}


def curriculum_weights(curriculum: str, progress: float) -> tuple[float, float]:
    """(w_depth, w_scan) at ``progress`` in [0, 1] of the training."""
    if curriculum == "static":
        return 0.5, 1.0
    if curriculum == "scan-only":
        return 0.0, 1.0
    s = 1.0 / (1.0 + math.exp(-(progress - 0.5) / 0.08))
    return 1.0 - 0.9 * s, 0.1 + 0.9 * s


def _height_sampler(args: TrainArgs, config: I2SConfig) -> HeightSampler:
    mode = args.heights
    if mode == "auto":
        mode = "bins" if config.conditioning == "height-bins" else "pair"
    low, high = config.h_max_range
    return HeightSampler(mode=mode, low=low, high=high, fixed=args.fixed_h_max)


def _write_yaml(path: Path, data: dict) -> None:
    atomic_write_bytes(path, yaml.safe_dump(data, sort_keys=False).encode())


def save_training_state(
    run: Path, model: I2S, optimizer: torch.optim.Optimizer, state: dict, max_shard_mb: float = 0.0
) -> None:
    """Weights (sharded above ``max_shard_mb`` when > 0), optimizer moments (flattened into safetensors) and the loop
    state, atomically."""
    from safetensors.torch import save

    save_model(model, run, max_shard_mb)
    tensors, meta = {}, {"optimizer_steps": {}}
    for index, entry in optimizer.state_dict()["state"].items():
        for name, value in entry.items():
            if name == "step":
                meta["optimizer_steps"][int(index)] = float(value)
            else:
                tensors[f"{index}.{name}"] = value.contiguous()
    atomic_write_bytes(run / "optimizer.safetensors", save(tensors))
    _write_yaml(run / "state.yaml", {**state, **meta})


def load_training_state(run: Path, model: I2S, optimizer: torch.optim.Optimizer) -> dict:
    """Restore what :func:`save_training_state` wrote; returns the loop state."""
    from safetensors.torch import load_file

    load_model_state(model, model_files(run)[0])
    state = yaml.safe_load((run / "state.yaml").read_text())
    tensors = load_file(run / "optimizer.safetensors")
    full = optimizer.state_dict()
    for index, step in state.pop("optimizer_steps").items():
        entry = {"step": torch.tensor(step)}
        for key, value in tensors.items():
            i, name = key.split(".", 1)
            if int(i) == int(index):
                entry[name] = value
        full["state"][int(index)] = entry
    optimizer.load_state_dict(full)
    return state


def train(args: TrainArgs, *, progress: bool = True) -> Path:
    """Train (or resume) an I2S model; returns the run folder. ``progress``: show progress bars (first process)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    device = torch_device(args.device)
    if world > 1:
        torch.distributed.init_process_group("nccl" if device.type == "cuda" else "gloo")
        if device.type == "cuda":
            device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
    run = Path(args.out)
    job = job_options(args)
    claim = partial(
        claim_output_dir,
        run,
        "train",
        job,
        resume=args.resume,
        overwrite=args.overwrite,
        inputs=[args.data],
        volatile=("workers", "device"),
    )
    if args.resume:
        if rank == 0:
            claim()  # the run must be this one: same options, same data
        config = from_dict(I2SConfig, yaml.safe_load((run / "config.yaml").read_text()), str(run / "config.yaml"))
    elif args.config_file:
        config = load_yaml(I2SConfig, args.config_file)
    elif args.preset or not args.init_from:
        config = preset(args.preset or "tiny-geo")
    else:
        config = load_yaml(I2SConfig, model_files(args.init_from)[1])
    if args.input_canvas and not args.resume:
        config = replace(config, input_canvas=args.input_canvas)
    torch.manual_seed(args.seed)
    heights = _height_sampler(args, config)
    common = {"limit": args.limit_frames, "progress": progress and rank == 0, "label_rule": args.labels}
    train_set = ScanSamples(args.data, "train", config, heights, augment=True, seed=args.seed, **common)
    val_set = ScanSamples(args.data, "val", config, heights, seed=args.seed + 1, **common)
    if not args.resume and rank == 0:
        claim()  # only now that the configuration and the data have been read: a mistake leaves no folder
    if world > 1:
        torch.distributed.barrier()
    model = build_model(config)
    if args.init_from:
        grown = load_grown_state(model, model_files(args.init_from)[0])
        if grown:
            log.info("grew %s into this configuration: %d tensors new or grown", args.init_from, len(grown))
    model = model.to(device)
    dense = config.head == "depth"
    bf16 = args.precision == "bf16" or (
        args.precision == "auto" and device.type == "cuda" and torch.cuda.is_bf16_supported()
    )
    optimizer = torch.optim.AdamW(model.parameter_groups(args.backbone_lr, args.head_lr, args.weight_decay))
    total_steps = args.epochs * math.ceil(len(train_set) / (args.batch_size * world))

    def lr_factor(step: int) -> float:  # 200 steps of warm-up, then a cosine decay to zero
        return min(1.0, (step + 1) / 200) * 0.5 * (1 + math.cos(math.pi * min(1.0, step / total_steps)))

    schedule = torch.optim.lr_scheduler.LambdaLR(optimizer, lr_factor)
    state = {"epoch": 0, "step": 0}
    if args.resume:
        state = load_training_state(run, model, optimizer)
        schedule.last_epoch = state["step"]
        for group, base in zip(optimizer.param_groups, schedule.base_lrs, strict=True):
            group["lr"] = base * lr_factor(state["step"])
        log.info("resuming %s at epoch %d", run, state["epoch"])
    elif rank == 0:
        _write_yaml(run / "train.yaml", asdict(args))
    # DINOv2's mask token and final norm take no part in the scan (the SDT reads intermediate layers).
    net = torch.nn.parallel.DistributedDataParallel(model, find_unused_parameters=True) if world > 1 else model
    writer = None
    if rank == 0:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(run / "tb"))
    history = yaml.safe_load((run / "history.yaml").read_text()) if (run / "history.yaml").is_file() else []
    history = [h for h in history if h["epoch"] < state["epoch"]]
    for epoch in range(state["epoch"], args.epochs):
        train_set.set_epoch(epoch)
        sampler = (
            torch.utils.data.DistributedSampler(train_set, world, rank, shuffle=True, seed=args.seed)
            if world > 1
            else torch.utils.data.RandomSampler(train_set, generator=torch.Generator().manual_seed(args.seed + epoch))
        )
        if world > 1:
            sampler.set_epoch(epoch)
        # A last partial batch is dropped (its noisy gradient), unless the split holds less than one batch.
        full = len(train_set) >= args.batch_size * world
        loader = torch.utils.data.DataLoader(
            train_set, batch_size=args.batch_size, sampler=sampler, num_workers=args.workers, drop_last=full
        )
        w_depth, w_scan = curriculum_weights(args.curriculum, (epoch + 0.5) / args.epochs)
        net.train()
        sums, count, started = dict.fromkeys(("depth", "loss"), 0.0), 0, time.perf_counter()
        bar = tqdm(loader, desc=f"epoch {epoch + 1}/{args.epochs}", unit="batch", disable=not progress or rank != 0)
        for batch in bar:
            batch = {k: v.to(device) for k, v in batch.items()}
            with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
                out = forward_batch(net, model, batch)
            out = {k: v.float() for k, v in out.items()}
            if dense:
                losses = depth_losses(out, batch)
                loss = losses["depth"]
            else:
                losses = scan_losses(out, batch, args.height_weight)
                loss = w_scan * (10.0 * losses["validity"] + losses["regression"]) + w_depth * losses["depth"]
                if "sweep_logits" in out and args.sweep_weight:
                    losses["sweep"] = sweep_loss(out, batch, model.decoder.motion.sweep.depths)
                    loss = loss + args.sweep_weight * losses["sweep"]
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            optimizer.step()
            schedule.step()
            state["step"] += 1
            for k in losses:
                sums[k] = sums.get(k, 0.0) + losses[k].item()
            sums["loss"] += loss.item()
            count += 1
            bar.set_postfix(loss=f"{sums['loss'] / count:.3f}")
        if rank == 0:
            metrics = {k: v / max(1, count) for k, v in sums.items()}
            metrics.update(validate(model, val_set, args.batch_size, device))
            metrics.update(epoch=epoch, w_depth=w_depth, w_scan=w_scan, seconds=time.perf_counter() - started)
            history.append({k: round(float(v), 5) if isinstance(v, float) else v for k, v in metrics.items()})
            for k, v in metrics.items():
                writer.add_scalar(f"epoch/{k}", v, epoch)
            state["epoch"] = epoch + 1
            save_training_state(run, model, optimizer, state, args.max_shard_mb)
            _write_yaml(run / "history.yaml", history)
            shown = ", ".join(f"{k} {v:.4g}" for k, v in history[-1].items() if k != "epoch")
            log.info("epoch %d/%d: %s", epoch + 1, args.epochs, shown)
        else:
            state["epoch"] = epoch + 1
    if writer is not None:
        writer.close()
    if world > 1:
        torch.distributed.destroy_process_group()
    return run


def forward_batch(net: torch.nn.Module, model: I2S | DepthNet, batch: dict[str, torch.Tensor]) -> dict:
    """The network's outputs on a batch of :class:`ScanSamples`; a multi-frame model also reads the earlier frames,
    whose matching features are computed without gradient, as a robot caches them (``net``: the model, or its
    distributed wrapper)."""
    if "history_images" not in batch:
        return net(batch["image"], batch["h_max"], batch["camera"])
    images = batch["history_images"]
    with torch.no_grad():
        features = model.match_features(images.flatten(0, 1)).unflatten(0, images.shape[:2])
    poses, valid = batch["history_poses"], batch["history_valid"]
    return net(batch["image"], batch["h_max"], batch["camera"], features, poses, valid)


@torch.no_grad()
def validate(model: I2S | DepthNet, samples: ScanSamples, batch_size: int, device: torch.device) -> dict[str, float]:
    """Validation losses and, for I2S, the scan MAE (m) over obstacle columns (predicted free counts r_max)."""
    model.eval()
    loader = torch.utils.data.DataLoader(samples, batch_size=batch_size)
    if isinstance(model, DepthNet):
        losses = []
        for batch in loader:
            batch = {k: v.to(device) for k, v in batch.items()}
            out = model(batch["image"], batch["h_max"], batch["camera"])
            losses.append(depth_losses(out, batch)["depth"].item())
        model.train()
        return {"val_depth": sum(losses) / max(1, len(losses))}
    total, errors, n = {"val_validity": 0.0, "val_regression": 0.0}, 0.0, 0.0
    batches = 0
    for batch in loader:
        batch = {k: v.to(device) for k, v in batch.items()}
        out = forward_batch(model, model, batch)
        losses = scan_losses(out, batch)
        total["val_validity"] += float(losses["validity"])
        total["val_regression"] += float(losses["regression"])
        batches += 1
        obstacle = batch["validity"] * batch["supervised"]
        r_true = torch.hypot(batch["x"], batch["z"])
        r_max = model.config.depth_max
        r_pred = torch.where(
            out["logit"] > 0, torch.hypot(out["x"], out["z"]).clamp(max=r_max), torch.full_like(r_true, r_max)
        )
        errors += float((torch.abs(r_pred - r_true) * obstacle).sum())
        n += float(obstacle.sum())
    model.train()
    return {**{k: v / max(1, batches) for k, v in total.items()}, "val_mae": errors / max(n, 1.0)}
