#!/usr/bin/env python3
"""Train the shipped cylinder/cone/cube detector offline and export it to ONNX.

Runs inside the virtual environment `make model` creates (.deps/train-venv, Ultralytics pinned in
tools/train-requirements.txt). Nothing is downloaded: the network is built from a model yaml
(`yolov8n.yaml` by default) with random weights, AMP checks and plots are off (both would fetch
files), and YOLO_OFFLINE is set.

Resumable: run the same command again after an interruption and training continues from the
run's last.pt (Ultralytics keeps the optimizer and schedule); a finished run goes straight to export.

Export: ONNX at a fixed input size (height x width, default 192 x 320: a 1280x720 image letterboxed
to 320 x 180 plus padding), opset 17, so the IR version is 8 (the issue allows <= 13); the script
checks it, checks the output layout, and writes the class names into the ONNX metadata (`names`,
as Ultralytics does).

`--init W` starts from weights W of an earlier run (a fresh schedule over --epochs), e.g. to
continue at a higher resolution; `--stop-after-epoch N` ends a run after epoch N of its
--epochs schedule (the shipped model's first stage was stopped that way).

Example (models/README.md records the exact commands of the shipped model):
  .deps/train-venv/bin/python tools/train_detector.py --data out/dataset/synth_s1_n650/data.yaml \
      --epochs 30 --imgsz 320 --run out/train/shapes_v8n --out models/shapes_yolov8n.onnx
"""

import argparse
import json
import os
import shutil
import sys
import time
from pathlib import Path

os.environ.setdefault("YOLO_OFFLINE", "1")


def parse_args():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True, help="data.yaml written by `stereograsp dataset synth`")
    p.add_argument("--model", default="yolov8n.yaml", help="Ultralytics model yaml (built from scratch)")
    p.add_argument("--epochs", type=int, default=30)
    p.add_argument("--imgsz", type=int, default=320, help="training image size (square, mosaic)")
    p.add_argument("--export-hw", default="192x320", help="ONNX input height x width")
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--run", required=True, help="run folder (weights/last.pt, best.pt, results.csv)")
    p.add_argument("--out", required=True, help="where to write the ONNX model")
    p.add_argument("--export-only", action="store_true", help="export the run's best.pt, do not train")
    p.add_argument("--init", help="start from these weights (a .pt of an earlier run of ours; nothing is downloaded)")
    p.add_argument("--warmup-epochs", type=float, default=3.0,
                   help="learning-rate warm-up epochs (Ultralytics' default 3; less when fine-tuning from --init)")
    p.add_argument("--stop-after-epoch", type=int, default=0,
                   help="end training after this epoch although the schedule runs to --epochs (0: run it all)")
    return p.parse_args()


def train(args, run):
    from ultralytics import YOLO

    last = run / "weights" / "last.pt"
    best = run / "weights" / "best.pt"
    done_marker = run / "finished.json"
    if done_marker.exists():
        print(f"train_detector: {run} already finished; exporting", flush=True)
        return best
    start = time.time()
    if last.exists():
        print(f"train_detector: resuming {last}", flush=True)
        YOLO(str(last)).train(resume=True)
    else:
        model = YOLO(args.model)
        if args.stop_after_epoch > 0:
            def stop_early(trainer):
                if trainer.epoch + 1 >= args.stop_after_epoch:
                    trainer.stop = True

            model.add_callback("on_fit_epoch_end", stop_early)
        model.train(
            data=str(Path(args.data).resolve()),
            epochs=args.epochs,
            imgsz=args.imgsz,
            batch=args.batch,
            workers=args.workers,
            device="cpu",
            # False: random weights from the yaml; a path: our own earlier weights.
            pretrained=str(Path(args.init).resolve()) if args.init else False,
            amp=False,
            plots=False,
            cache="ram",
            seed=args.seed,
            deterministic=True,
            close_mosaic=max(1, args.epochs // 6),
            warmup_epochs=args.warmup_epochs,
            patience=args.epochs,
            project=str(run.parent.resolve()),
            name=run.name,
            exist_ok=True,
            verbose=False,
        )
    done_marker.write_text(json.dumps({"seconds_last_session": time.time() - start}) + "\n")
    return best


def export(args, weights):
    import onnx
    from ultralytics import YOLO

    h, w = (int(v) for v in args.export_hw.lower().split("x"))
    model = YOLO(str(weights))
    exported = Path(model.export(format="onnx", imgsz=(h, w), opset=17, simplify=True, dynamic=False))
    proto = onnx.load(str(exported))
    if proto.ir_version > 13:
        sys.exit(f"train_detector: {exported} has IR version {proto.ir_version}; ONNX Runtime 1.31 needs <= 13")
    dims = [d.dim_value for d in proto.graph.output[0].type.tensor_type.shape.dim]
    names = model.names
    if dims[:2] != [1, 4 + len(names)]:
        sys.exit(f"train_detector: unexpected output shape {dims} for {len(names)} classes")
    meta = {p.key: p.value for p in proto.metadata_props}
    if "names" not in meta:
        entry = proto.metadata_props.add()
        entry.key, entry.value = "names", str(names)
        onnx.save(proto, str(exported))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(exported, out)
    size_mb = out.stat().st_size / 1e6
    print(f"train_detector: wrote {out} ({size_mb:.1f} MB, IR {proto.ir_version}, input 1x3x{h}x{w}, output {dims}, names {names})")


def main():
    args = parse_args()
    run = Path(args.run)
    weights = run / "weights" / "best.pt" if args.export_only else train(args, run)
    if not weights.exists():
        sys.exit(f"train_detector: no weights at {weights}")
    export(args, weights)


if __name__ == "__main__":
    main()
