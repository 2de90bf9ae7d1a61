#!/usr/bin/env bash
# `make model`: the shipped detector from nothing, offline after the pip install.
#   1. a virtual environment with the pinned Ultralytics (tools/train-requirements.txt);
#   2. the synthetic training set (`stereograsp dataset synth`), unless it is already there;
#   3. training in seven stages, as the shipped model was made (models/README.md):
#      stage 1 at 320 px from random weights (a 30-epoch schedule, stopped after epoch 16),
#      stage 2 at 480 px from stage 1's best weights (16 epochs),
#      stage 3 at 480 px from stage 2's best weights (a fresh 10-epoch schedule),
#      stage 4 at 480 px from stage 3's best weights (a fresh 16-epoch schedule),
#      stage 5 at 480 px from stage 4's best weights on 1200 new scenes (800 synth scenes of
#      data-set seed 2 and 400 tabletop scenes of seed 3; 8 epochs, 1 warm-up epoch), exported
#      at 288 x 480;
#      stage 6 at 480 px from stage 5's weights, recovered from its ONNX export
#      (tools/onnx_to_pt.py: batch-norm statistics from 40 tabletop scenes of data-set seed
#      SEED+3), on 600 new scenes (200 synth scenes of seed SEED+3 and 400 tabletop scenes of
#      seed SEED+4; 8 epochs, 1 warm-up epoch);
#      stage 7 at 640 px from stage 6's best weights on stage 6's scenes (5 epochs, 1 warm-up
#      epoch), exported at 384 x 640: the shipped model;
#      each stage is resumable: rerun after an interruption;
#   4. the localisation chain's int8 model, the shipped model quantised
#      (tools/quantize_model.py), and its held-out evaluation;
#   5. the validation (300 scenes, seeds 6 000 000 +: they chose the threshold) and held-out
#      (300 scenes, seeds 7 000 000 +) evaluations on freshly rendered tabletop scenes.
# Settings (environment): SEED, SCENES, MODEL_OUT, INT8_OUT, BIN, VENV.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
BIN="${BIN:-target/release/stereograsp}"
SEED="${SEED:-1}"
SCENES="${SCENES:-650}"
MODEL_OUT="${MODEL_OUT:-models/shapes_yolov8n.onnx}"
INT8_OUT="${INT8_OUT:-models/shapes_yolov8n_int8.onnx}"
VENV="${VENV:-.deps/train-venv}"
DATA="out/dataset/synth_s${SEED}_n${SCENES}"
RUN1="out/train/shapes_v8n_s${SEED}"
RUN2="out/train/shapes_v8n_s${SEED}_480"
RUN3="out/train/shapes_v8n_s${SEED}_480_s3"
RUN4="out/train/shapes_v8n_s${SEED}_480_s4"
# Stage 5's new scenes: the two data-set seeds after SEED (2 and 3 for the shipped model).
SEED5A=$((SEED + 1))
SEED5B=$((SEED + 2))
RUN5="out/train/shapes_v8n_s${SEED}_480_s5mix"
DATA5_SYNTH="out/dataset/synth_s${SEED5A}_n800"
DATA5_TABLE="out/dataset/tabletop_s${SEED5B}_n400"
DATA5="out/dataset/mix_s${SEED5A}_s${SEED5B}"

# A two-set data list: renders N_SYNTH synth scenes (seed A) and N_TABLE tabletop scenes
# (seed B) unless they are there, and writes OUT/data.yaml listing both sets' folders.
mix_data() {
    local stage=$1 synth=$2 n_synth=$3 seed_a=$4 table=$5 n_table=$6 seed_b=$7 out=$8
    if [ ! -f "$synth/data.yaml" ]; then
        "$BIN" dataset synth --out "$synth" --n "$n_synth" --seed "$seed_a" --val-every 13
    fi
    if [ ! -f "$table/data.yaml" ]; then
        "$BIN" dataset synth --out "$table" --n "$n_table" --seed "$seed_b" \
            --scene config/scenes/tabletop.toml --val-every 13
    fi
    mkdir -p "$out"
    cat > "$out/data.yaml" <<EOF
# Stage $stage: data-set seed $seed_a ($n_synth synth scenes) and seed $seed_b ($n_table tabletop scenes).
train:
  - '$ROOT/$synth/images/train'
  - '$ROOT/$table/images/train'
val:
  - '$ROOT/$synth/images/val'
  - '$ROOT/$table/images/val'
names:
  0: cylinder
  1: cone
  2: cube
EOF
}

if [ ! -x "$VENV/bin/python" ] || ! cmp -s tools/train-requirements.txt "$VENV/requirements.txt"; then
    echo "model: creating $VENV (pinned Ultralytics, CPU training)"
    python3 -m venv "$VENV"
    "$VENV/bin/pip" install --quiet --disable-pip-version-check -r tools/train-requirements.txt
    cp tools/train-requirements.txt "$VENV/requirements.txt"
fi
if [ ! -f "$DATA/data.yaml" ]; then
    "$BIN" dataset synth --out "$DATA" --n "$SCENES" --seed "$SEED" --val-every 13
fi
"$VENV/bin/python" tools/train_detector.py --data "$DATA/data.yaml" --epochs 30 \
    --stop-after-epoch 16 --imgsz 320 --export-hw 192x320 --run "$RUN1" \
    --out "out/train/stage1_yolov8n_320.onnx"
"$VENV/bin/python" tools/train_detector.py --data "$DATA/data.yaml" --epochs 16 --imgsz 480 \
    --export-hw 288x480 --init "$RUN1/weights/best.pt" --run "$RUN2" \
    --out "out/train/stage2_yolov8n_480.onnx"
"$VENV/bin/python" tools/train_detector.py --data "$DATA/data.yaml" --epochs 10 --imgsz 480 \
    --export-hw 288x480 --init "$RUN2/weights/best.pt" --run "$RUN3" \
    --out "out/train/stage3_yolov8n_480.onnx"
"$VENV/bin/python" tools/train_detector.py --data "$DATA/data.yaml" --epochs 16 --imgsz 480 \
    --export-hw 288x480 --init "$RUN3/weights/best.pt" --run "$RUN4" \
    --out "out/train/stage4_yolov8n_480.onnx"
mix_data 5 "$DATA5_SYNTH" 800 "$SEED5A" "$DATA5_TABLE" 400 "$SEED5B" "$DATA5"
"$VENV/bin/python" tools/train_detector.py --data "$DATA5/data.yaml" --epochs 8 \
    --warmup-epochs 1 --imgsz 480 --export-hw 288x480 --init "$RUN4/weights/best.pt" \
    --run "$RUN5" --out "out/train/stage5_yolov8n_480.onnx"
# Stage 6: data-set seeds SEED+3 (synth, and the batch-norm statistics) and SEED+4 (tabletop):
# 4 and 5 for the shipped model. It starts from stage 5's ONNX export, as the shipped model did
# (the session that trained it no longer had stage 5's checkpoint; the recovered network
# computes the same function, checked by onnx_to_pt.py against ONNX Runtime).
SEED6A=$((SEED + 3))
SEED6B=$((SEED + 4))
BN_STATS="out/dataset/bn_stats_s${SEED6A}"
RECOVERED="out/train/recovered/stage5_s${SEED}.pt"
DATA6_SYNTH="out/dataset/synth_s${SEED6A}_n200"
DATA6_TABLE="out/dataset/tabletop_s${SEED6B}_n400"
DATA6="out/dataset/mix_s${SEED6A}_s${SEED6B}"
RUN6="out/train/shapes_v8n_s${SEED}_480_s6mix"
if [ ! -f "$BN_STATS/data.yaml" ]; then
    "$BIN" dataset synth --out "$BN_STATS" --n 40 --seed "$SEED6A" \
        --scene config/scenes/tabletop.toml --val-every 13
fi
if [ ! -f "$RECOVERED" ]; then
    "$VENV/bin/python" tools/onnx_to_pt.py --onnx "out/train/stage5_yolov8n_480.onnx" \
        --images "$BN_STATS/images/train" --out "$RECOVERED"
fi
mix_data 6 "$DATA6_SYNTH" 200 "$SEED6A" "$DATA6_TABLE" 400 "$SEED6B" "$DATA6"
"$VENV/bin/python" tools/train_detector.py --data "$DATA6/data.yaml" --epochs 8 \
    --warmup-epochs 1 --imgsz 480 --export-hw 288x480 --init "$RECOVERED" \
    --run "$RUN6" --out "out/train/stage6_yolov8n_480.onnx"
# Stage 7: the same scenes at 640 px (input 384 x 640: the 1280x720 image at half size).
RUN7="out/train/shapes_v8n_s${SEED}_640_s7"
"$VENV/bin/python" tools/train_detector.py --data "$DATA6/data.yaml" --epochs 5 \
    --warmup-epochs 1 --imgsz 640 --export-hw 384x640 --init "$RUN6/weights/best.pt" \
    --run "$RUN7" --out "$MODEL_OUT"
# The localisation chain's int8 model: stage 7 statically quantised (tools/quantize_model.py),
# calibrated on both views of 30 tabletop scenes of data-set seed 5 (scene seeds 5 000 000 +,
# stage 5's training seeds).
for i in $(seq 0 29); do
    [ -f "out/quant_calib/s$i/right.png" ] || "$BIN" render --scene config/scenes/tabletop.toml \
        --seed $((5000000 + i)) --out "out/quant_calib/s$i" >/dev/null
done
"$VENV/bin/python" tools/quantize_model.py --model "$MODEL_OUT" \
    --images 'out/quant_calib/*/left.png' 'out/quant_calib/*/right.png' --out "$INT8_OUT"
mkdir -p out/experiments
"$BIN" experiment detect --scenes 300 --seed 7000000 --no-mirror \
    --model "$INT8_OUT" --json out/experiments/detect_int8.json \
    --markdown out/experiments/detect_int8.md
"$BIN" experiment detect --scenes 300 --seed 6000000 --model "$MODEL_OUT" \
    --json out/experiments/detect_validation.json --markdown out/experiments/detect_validation.md
"$BIN" experiment detect --scenes 300 --seed 7000000 --model "$MODEL_OUT" \
    --json out/experiments/detect.json --markdown out/experiments/detect.md
