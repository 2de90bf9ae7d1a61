#!/usr/bin/env bash
# `make model`: the shipped detector from nothing, offline after the pip install.
#   1. a virtual environment with the pinned Ultralytics (tools/train-requirements.txt);
#   2. the synthetic training set (`stereograsp dataset synth`), unless it is already there;
#   3. training (tools/train_detector.py; resumable: rerun after an interruption);
#   4. the held-out evaluation on 300 freshly rendered tabletop scenes.
# Settings (environment): SEED, SCENES, EPOCHS, IMGSZ, MODEL_OUT.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
BIN="${BIN:-target/release/stereograsp}"
SEED="${SEED:-1}"
SCENES="${SCENES:-650}"
EPOCHS="${EPOCHS:-30}"
IMGSZ="${IMGSZ:-320}"
MODEL_OUT="${MODEL_OUT:-models/shapes_yolov8n.onnx}"
VENV=.deps/train-venv
DATA="out/dataset/synth_s${SEED}_n${SCENES}"
RUN="out/train/shapes_v8n_s${SEED}"

if [ ! -x "$VENV/bin/python" ] || ! cmp -s tools/train-requirements.txt "$VENV/requirements.txt"; then
    echo "model: creating $VENV (pinned Ultralytics, CPU training)"
    python3 -m venv "$VENV"
    "$VENV/bin/pip" install --quiet --disable-pip-version-check -r tools/train-requirements.txt
    cp tools/train-requirements.txt "$VENV/requirements.txt"
fi
if [ ! -f "$DATA/data.yaml" ]; then
    "$BIN" dataset synth --out "$DATA" --n "$SCENES" --seed "$SEED" --val-every 13
fi
"$VENV/bin/python" tools/train_detector.py --data "$DATA/data.yaml" --epochs "$EPOCHS" \
    --imgsz "$IMGSZ" --run "$RUN" --out "$MODEL_OUT"
mkdir -p out/experiments
"$BIN" experiment detect --scenes 300 --seed 7000000 --model "$MODEL_OUT" \
    --json out/experiments/detect.json --markdown out/experiments/detect.md
