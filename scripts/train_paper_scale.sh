#!/usr/bin/env bash
# The paper-scale training of both networks, end to end, resumable at every step.
#
#   scripts/train_paper_scale.sh OUT [PARALLEL_SHARDS] [GPUS]
#
# 1. datasets: 198,000 event samples (180,000 train + 18,000 validation; 150 x 150) and
#    200,000 RGB-D pairs (184 x 184), written as deterministic shards, PARALLEL_SHARDS at a time
#    (each shard is one process; re-running skips shards that exist and validate);
# 2. training with the paper's schedule (Adam, lr 1e-3, batch 256, 40 epochs, lr x0.3 every 8),
#    on GPUS processes with torchrun/DDP (1: a plain process); re-running continues from last.pt;
# 3. validation on fresh samples and an ONNX export of each best checkpoint.
# Measured on a 2-core CPU (docs/training.md): event generation 0.05 s/sample/core, training
# 30-39 samples/s at 150 px: about 3 core-hours of data and 2-3 days of CPU training per net.
set -euo pipefail
OUT=${1:?usage: $0 OUT [PARALLEL_SHARDS] [GPUS]}
PAR=${2:-$(nproc)}
GPUS=${3:-1}
RGBDE=${RGBDE:-rgbde}
mkdir -p "$OUT"
train() {  # kind data run
  if [ "$GPUS" -gt 1 ]; then
    torchrun --standalone --nproc_per_node="$GPUS" -m rgbde.learn.train "$1" --config paper --data "$2" --out "$3"
  else
    "$RGBDE" train "$1" --config paper --data "$2" --out "$3"
  fi
}
seq 0 197 | xargs -P "$PAR" -I{} "$RGBDE" dataset event --config paper --n 198000 --seed 1 --shard {}/198 \
  --out "$OUT/event-data" --no-progress
seq 0 199 | xargs -P "$PAR" -I{} "$RGBDE" dataset frame --config paper --n 200000 --seed 1 --shard {}/200 \
  --out "$OUT/frame-data" --no-progress
train event "$OUT/event-data" "$OUT/event-run"
train frame "$OUT/frame-data" "$OUT/frame-run"
for kind in event frame; do
  "$RGBDE" validate "$kind" --samples 500 --seed 123 --weights "$OUT/$kind-run/best.safetensors" --json \
    > "$OUT/$kind-validate.json"
  "$RGBDE" export "$kind" --weights "$OUT/$kind-run/best.safetensors" --out "$OUT/$kind.onnx"
done
echo "weights: $OUT/event-run/best.safetensors $OUT/frame-run/best.safetensors (validation in $OUT/*-validate.json)"
