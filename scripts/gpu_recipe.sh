#!/usr/bin/env bash
# The multi-frame I2S at a size the CPU cannot train: one GPU, ~16 CPU cores, about 10 minutes (docs/perception.md).
#
#   scripts/gpu_recipe.sh OUT          render 30,000 frames of drives on every core, train a DINOv2-S-wide
#                                      tiny-geo-motion (384 wide, 12 layers) for 20 epochs in bf16, export it to
#                                      ONNX and evaluate it on the held-out scenes; the weights are left in shards
#                                      of at most 16 MB (OUT/model/model-0000k-of-0000n.safetensors + index)
#   scripts/gpu_recipe.sh OUT --tiny   the same steps at a toy size on the CPU, in about a minute (the tests run it)
#
# Every step resumes where an interrupted run stopped (synth --resume, train --resume). Nothing is downloaded.
# AGNINAV (default: agninav on PATH) and PYTHON (default: python3) name the programs to use.
set -euo pipefail

out=${1:?usage: scripts/gpu_recipe.sh OUT [--tiny]}
agninav=${AGNINAV:-agninav}
python=${PYTHON:-python3}
if [[ ${2:-} == --tiny ]]; then
  scenes=4 frames=4 drive=4 width=56 height=42 columns=28 hidden=32 layers=2 heads=2 epochs=1 batch=4 device=cpu
else
  scenes=3000 frames=10 drive=5 width=168 height=126 columns=168 hidden=384 layers=12 heads=6 epochs=20 batch=128
  device=cuda
fi
workers=$(nproc)
mkdir -p "$out"

resume() { [[ -f $1/job.yaml ]] && echo --resume || true; }

# 1. Data: drives with odometry (the multi-frame model's input), split by scene.
# shellcheck disable=SC2046
"$agninav" synth --out "$out/data" --scenes "$scenes" --frames-per-scene "$frames" --sequence-length "$drive" \
  --width "$width" --height "$height" --seed 71 --val-fraction 0.25 --test-fraction 0.25 --workers "$workers" -q \
  $(resume "$out/data")

# 2. The network: tiny-geo-motion with a wider, deeper ViT (DINOv2-S's width and depth at 12 layers).
"$python" - "$out/config.yaml" "$width" "$height" "$columns" "$hidden" "$layers" "$heads" <<'EOF'
import sys
from dataclasses import replace

from agninav.config import save_yaml
from agninav.perception.config import BackboneConfig, preset

path, width, height, columns, hidden, layers, heads = sys.argv[1], *map(int, sys.argv[2:])
feature_layers = tuple(sorted({max(1, layers * k // 4) for k in (1, 2, 3, 4)}))
backbone = BackboneConfig(hidden_size=hidden, layers=layers, heads=heads, feature_layers=feature_layers)
config = replace(
    preset("tiny-geo-motion"),
    preset="gpu-geo-motion",
    image_width=width,
    image_height=height,
    columns=columns,
    backbone=backbone,
)
save_yaml(config, path)
EOF

# 3. Training in bf16, weights in shards of at most 16 MB.
# shellcheck disable=SC2046
"$agninav" train --data "$out/data" --out "$out/model" --config "$out/config.yaml" --epochs "$epochs" \
  --batch-size "$batch" --height-weight 4 --seed 71 --device "$device" --precision bf16 --max-shard-mb 16 \
  --workers $((workers > 8 ? 8 : workers)) -q $(resume "$out/model")

# 4. ONNX (the model and its matching-feature graph) and the held-out table.
"$agninav" export --model "$out/model" --out "$out/model/model.onnx" --overwrite
"$agninav" evaluate perception --model "$out/model" --data "$out/data" --split test --device "$device" \
  --out "$out/evaluation" --overwrite -q
echo "model: $out/model (shards + model.onnx); table: $out/evaluation/perception.md"
