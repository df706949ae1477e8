"""How often a multi-frame model's plane sweep alone picks the true depth: is there depth in the motion?

    .venv/bin/python scripts/sweep_accuracy.py --model default --data runs/seq-test --limit 200

For every frame of the split's drives that has earlier frames (the training samples' rule without augmentation:
the two latest), the cost volume's best plane at each pixel (half the input resolution) against the plane
nearest the rendered depth, over pixels with a depth in the sweep's range where motion says anything. Printed:
the share within one plane of the truth, for the model's learnt matching features and for plain features (the
image's local contrast, no learning), and what guessing would give (3 of K planes).
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np
import torch
from torch.nn import functional as F

from agninav.data.format import Dataset
from agninav.perception.checkpoint import load_model
from agninav.perception.data import HeightSampler, ScanSamples
from agninav.perception.predict import default_model_path


def plain_features(images: torch.Tensor) -> torch.Tensor:
    """(B, 3, H, W) -> unit-length local contrast at half resolution (the baseline without learning)."""
    half = F.avg_pool2d(images, 2, ceil_mode=True)
    return F.normalize(half - F.avg_pool2d(half, 5, 1, 2), dim=1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="default", help="a multi-frame model (default: the built-in one)")
    parser.add_argument("--data", required=True, help="a dataset of drives (agninav synth --sequence-length)")
    parser.add_argument("--split", default="test")
    parser.add_argument("--limit", type=int, default=200, help="frames of the split to read")
    args = parser.parse_args()
    model = load_model(default_model_path() if args.model == "default" else args.model)
    if not model.config.history:
        parser.error(f"{args.model}: a single-frame model has no plane sweep")
    samples = ScanSamples(args.data, args.split, model.config, HeightSampler("bins"), limit=args.limit, progress=False)
    dataset = Dataset(args.data)
    sweep = model.decoder.motion.sweep
    inverse = 1.0 / sweep.depths.numpy()
    near = {"learnt": 0, "plain": 0}
    pixels = 0
    for i in range(len(samples)):
        item = samples[i]
        if item["history_valid"].sum() == 0:
            continue
        history = (item["history_poses"][None], item["history_valid"][None], item["camera"][None])
        with torch.no_grad():
            image = (item["image"][None] - model.mean) / model.std
            costs = {
                "learnt": sweep(
                    model.decoder.motion.match(image), model.match_features(item["history_images"])[None], *history
                ),
                "plain": sweep(
                    plain_features(item["image"][None]), plain_features(item["history_images"])[None], *history
                ),
            }
        h, w = costs["learnt"].shape[-2:]
        depth = cv2.resize(dataset.frame(samples.frame_ids[i]).depth, (w, h), interpolation=cv2.INTER_NEAREST)
        counted = (depth >= sweep.depths.min().item()) & (depth <= sweep.depths.max().item())
        counted &= costs["learnt"][0].abs().sum(0).numpy() > 0
        truth = np.abs(1.0 / np.maximum(depth, 1e-3)[..., None] - inverse).argmin(-1)
        for name, cost in costs.items():
            near[name] += int(((np.abs(cost[0].argmax(0).numpy() - truth) <= 1) & counted).sum())
        pixels += int(counted.sum())
    k = len(inverse)
    print(f"{pixels} pixels of {args.data} ({args.split}, first {args.limit} frames), {k} planes:")
    for name, hits in near.items():
        print(f"  {name} features: best plane within one of the truth {hits / max(pixels, 1):.1%}")
    print(f"  guessing: {3 / k:.1%}")


if __name__ == "__main__":
    main()
