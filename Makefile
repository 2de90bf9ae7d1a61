# The two commands: `make demo` runs the main job, `make test` runs every check.
# Both install what they need first (tools/setup.sh) and are safe to run twice.

CARGO ?= cargo
DEMO_OUT ?= out/demo
SEED ?= 1
BIN := $(or $(CARGO_TARGET_DIR),target)/release/stereograsp
# OpenCV (Debian's libopencv-dev, installed by tools/setup.sh): chessboard corners in
# `calibrate stereo --images`, and the side-by-side tests and benchmark rows.
FEATURES ?= --features opencv

.PHONY: all setup build test demo bench experiment model fmt clean

all: build

setup:
	@bash tools/setup.sh

build: setup
	$(CARGO) build --release $(FEATURES)

test: setup
	$(CARGO) fmt --check
	$(CARGO) clippy --all-targets -- -D warnings
	$(CARGO) clippy --all-targets $(FEATURES) -- -D warnings
	$(CARGO) test --all-targets $(FEATURES)
	$(CARGO) test --doc $(FEATURES)

# Until later issues give it the pick-and-place job, the demo renders a ground-truth stereo
# scene, detects and pairs its objects with the shipped model, locates them (grasp points with
# covariances, an overlay to check by eye), shows its calibration, and prints the full-rig vs
# parallel-rig triangulation table.
demo: build
	$(BIN) render --scene config/scenes/tabletop.toml --seed $(SEED) --out "$(DEMO_OUT)" --depth --labels
	$(BIN) detect --left "$(DEMO_OUT)/left.png" --right "$(DEMO_OUT)/right.png" --calib "$(DEMO_OUT)/rig.toml" --json "$(DEMO_OUT)/detections.json" --overlay "$(DEMO_OUT)/detections.png"
	$(BIN) locate --left "$(DEMO_OUT)/left.png" --right "$(DEMO_OUT)/right.png" --calib "$(DEMO_OUT)/rig.toml" --json "$(DEMO_OUT)/located.json" --overlay "$(DEMO_OUT)/located.png"
	$(BIN) calib show "$(DEMO_OUT)/rig.toml"
	$(BIN) experiment rig-model --points 200 --json "$(DEMO_OUT)/rig_model.json" --markdown "$(DEMO_OUT)/rig_model.md"
	@echo "demo: wrote $(DEMO_OUT)/ (left.png right.png rig.toml truth.json depth_*.pfm labels_*.png detections.json detections.png located.json located.png rig_model.json rig_model.md)"

# Full-size experiment tables and benchmarks (not part of `make test`).
experiment: build
	$(BIN) experiment rig-model --json out/experiments/rig_model.json --markdown out/experiments/rig_model.md
	$(BIN) experiment locate --scenes 300 --seed 8000000 --json out/experiments/locate.json --report out/experiments/locate
	$(BIN) experiment locate --scenes 300 --seed 8000000 --truth-boxes --json out/experiments/locate_truth_boxes.json --report out/experiments/locate_truth_boxes

# The shipped detector from nothing: training environment, synthetic data, training (about 7.2
# hours on 2 cores, seven stages; resumable), export to ONNX and the held-out evaluation
# (tools/make_model.sh).
model: build
	BIN=$(BIN) bash tools/make_model.sh

# The features benchmark's OpenCV rows (SIFT, ORB, AKAZE) need the opencv feature.
bench: setup
	$(CARGO) bench $(FEATURES)

fmt:
	$(CARGO) fmt

clean:
	$(CARGO) clean
	rm -rf out
