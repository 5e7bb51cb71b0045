#!/usr/bin/env bash
# One GPU, at most 9 minutes: train a MiT-B0-sized SegFormer from scratch with mixed precision on
# every real source under DATA (minus the held-out sequences, one per source; each source drawn
# equally often, --balance-sources), score it on the
# held-out sequences, export ONNX, and check that every file in the output folder is <= 16 MB.
#
#   tools/train_gpu.sh [OUT]                      # on an H100 / H200 (defaults below)
#   DEVICE=cpu AMP= MINUTES=0.5 MAX_STEPS=3 BATCH=2 CROP=128 THREADS=1 tools/train_gpu.sh /tmp/smoke
#                                                 # the same path end to end on a CPU, a few steps
#   tools/train_gpu.sh --pack artifacts/aerial    # copy DATA into the checkout for a lent device
#
# A lent device machine gets the checkout only (64 MiB at most), not ../shared: first pack the
# data into an ignored folder (training JPEGs re-encoded at quality 80 to fit; held-out sequences
# and all labels byte for byte), then run there with that folder carried, e.g.
#   run(command="DATA=artifacts/aerial tools/train_gpu.sh $OUT/seg_gpu", carry=["artifacts/aerial"])
# The device's python3 has torch, transformers, onnx and onnxruntime; .venv is not carried.
#
# Everything lands in OUT: checkpoint.pt (resumes when rerun), train_record.json, model/
# (model.onnx, model.safetensors fp16, config.json, safeland_preprocessing.json) and heldout.json
# (`safeland eval-segmenter` of model/ on the held-out sequences). Ship model/ only if it beats the
# CPU model on heldout.json (see the model card). The images never go into the repository; a
# shipped model says in its card that it was trained on TU Graz and Aeroscapes (research use).
set -euo pipefail

cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
[ -x "$PY" ] || PY=python3

DATA=${DATA:-../shared/data/aerial}
HOLDOUT=${HOLDOUT:-aeroscapes_seq7,graz_seq6}

if [ "${1:-}" = "--pack" ]; then
    dest=${2:?usage: tools/train_gpu.sh --pack DEST}
    "$PY" - "$DATA" "$dest" "$HOLDOUT" <<'EOF'
import shutil
import sys
from pathlib import Path

import cv2

src, dest, held = Path(sys.argv[1]), Path(sys.argv[2]), set(sys.argv[3].split(","))
for f in sorted(src.glob("*/*/*")):
    out = dest / f.relative_to(src)
    out.parent.mkdir(parents=True, exist_ok=True)
    seq = f.relative_to(src).parts[0]
    if f.suffix.lower() == ".jpg" and seq not in held:
        img = cv2.imread(str(f))
        if img is None:
            sys.exit(f"train_gpu: {f} does not decode")
        cv2.imwrite(str(out), img, [cv2.IMWRITE_JPEG_QUALITY, 80])
    else:
        shutil.copyfile(f, out)
EOF
    du -sh "$dest"
    exit 0
fi

OUT=${1:-artifacts/seg_gpu_b0}
DEVICE=${DEVICE:-cuda}
AMP=${AMP---amp}
ARCH=${ARCH:-mit-b0}
# training-step time; startup, data loading (~10 s), the held-out scoring and the export fit in
# the rest of the 9 minutes
MINUTES=${MINUTES:-6.5}
MAX_STEPS=${MAX_STEPS:-0}
BATCH=${BATCH:-16}
CROP=${CROP:-512}
LR=${LR:-0.0006}
THREADS=${THREADS:-8}
EVAL_EVERY=${EVAL_EVERY:-2}
MAX_BYTES=$((16 * 1000 * 1000))
[ -d "$DATA" ] || { echo "train_gpu: $DATA: no such data folder (set DATA)" >&2; exit 2; }
start=$(date +%s)

# shellcheck disable=SC2086  # AMP is one flag or empty
PYTHONUNBUFFERED=1 "$PY" -m safeland train-segmenter --device "$DEVICE" $AMP --arch "$ARCH" \
    --out "$OUT" --data "$DATA" --holdout "$HOLDOUT" --minutes "$MINUTES" \
    --max-steps "$MAX_STEPS" --batch "$BATCH" --crop "$CROP" --lr "$LR" --threads "$THREADS" \
    --eval-every "$EVAL_EVERY" --color-aug --balance-sources --phase "gpu-$ARCH"

held=()
IFS=, read -r -a seqs <<<"$HOLDOUT"
for s in "${seqs[@]}"; do held+=("$DATA/$s"); done
"$PY" -m safeland eval-segmenter "${held[@]}" --model "$OUT/model" --threads "$THREADS" \
    --json "$OUT/heldout.json"

status=0
for f in "$OUT"/model/*; do
    size=$(stat -c %s "$f")
    if [ "$size" -gt "$MAX_BYTES" ]; then
        echo "train_gpu: $f is $size bytes, over the 16 MB limit" >&2
        status=1
    fi
done
du -b "$OUT"/model/* | sort -n
echo "train_gpu: $(($(date +%s) - start)) s in all, output in $OUT"
exit $status
