#!/usr/bin/env python3
"""Recover trainable Ultralytics weights (.pt) from one of our YOLOv8 ONNX exports.

Training runs live under out/, which a fresh clone does not have; the shipped ONNX model does
live in git. Its convolutions are the trained ones with each batch norm folded in
(W' = W * g / sqrt(v + eps), b' = ...). This script rebuilds the network from the model yaml,
copies every folded weight and bias across by name, and unfolds each batch norm so that the
network computes exactly the exported function *and* trains like a normal one:

  1. every batch norm first acts as "add b'" (mean 0, variance 1 - eps, scale 1, shift b');
  2. the images given (`--images`, e.g. a rendered data set) are run through it in eval mode,
     recording each convolution's per-channel output mean m and variance v;
  3. the batch norm becomes scale sqrt(v + eps), shift b' + m, running mean m, variance v: the
     same function in eval mode, and in train mode batch statistics near m and v leave it
     nearly unchanged (a batch norm reset to mean 0, variance 1 would rescale every layer).

Checks: the rebuilt network's raw output equals ONNX Runtime's on the same tensor to 1e-3
relative, or the script fails. The result loads with `tools/train_detector.py --init`.

  .deps/train-venv/bin/python tools/onnx_to_pt.py --onnx out/train/stage5_yolov8n_480.onnx \
      --images out/dataset/bn_stats_s4/images/train --out out/train/recovered/stage5_s1.pt
"""

import argparse
import ast
import os
import sys
from pathlib import Path

os.environ.setdefault("YOLO_OFFLINE", "1")


def parse_args():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--onnx", required=True, help="an Ultralytics YOLOv8 ONNX export of ours")
    p.add_argument("--model", default="yolov8n.yaml", help="the model yaml it was trained from")
    p.add_argument("--images", required=True, help="folder of training-like images for the statistics")
    p.add_argument("--max-images", type=int, default=64)
    p.add_argument("--out", required=True, help="where to write the .pt")
    return p.parse_args()


def letterbox(path, h, w):
    import cv2
    import numpy as np

    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        sys.exit(f"onnx_to_pt: {path}: not an image")
    s = min(h / img.shape[0], w / img.shape[1])
    nh, nw = round(img.shape[0] * s), round(img.shape[1] * s)
    resized = cv2.resize(img, (nw, nh), interpolation=cv2.INTER_AREA)
    out = np.full((h, w, 3), 114, np.uint8)
    top, left = (h - nh) // 2, (w - nw) // 2
    out[top:top + nh, left:left + nw] = resized
    return out[:, :, ::-1].transpose(2, 0, 1).astype(np.float32) / 255.0


def main():
    args = parse_args()
    import numpy as np
    import onnx
    import onnxruntime as ort
    import torch
    from onnx import numpy_helper
    from ultralytics.nn.modules.conv import Conv
    from ultralytics.nn.tasks import DetectionModel

    proto = onnx.load(args.onnx)
    meta = {p.key: p.value for p in proto.metadata_props}
    names = ast.literal_eval(meta["names"])
    h, w = ast.literal_eval(meta["imgsz"])
    weights = {i.name: torch.from_numpy(numpy_helper.to_array(i).copy()) for i in proto.graph.initializer}

    model = DetectionModel(args.model, nc=len(names), verbose=False)
    model.names = names
    convs = {name: m for name, m in model.named_modules() if isinstance(m, Conv) and hasattr(m, "bn")}
    used = set()
    with torch.no_grad():
        for name, m in convs.items():
            wk, bk = f"{name}.conv.weight", f"{name}.conv.bias"
            if wk not in weights or bk not in weights:
                sys.exit(f"onnx_to_pt: {args.onnx}: no {wk} / {bk}: not an export of {args.model}")
            m.conv.weight.copy_(weights[wk])
            eps = m.bn.eps
            m.bn.weight.fill_(1.0)
            m.bn.bias.copy_(weights[bk])
            m.bn.running_mean.zero_()
            m.bn.running_var.fill_(1.0 - eps)
            used.update((wk, bk))
        state = model.state_dict()
        for key, value in weights.items():
            if key in state and key not in used:
                if state[key].shape != value.shape:
                    sys.exit(f"onnx_to_pt: {key}: shape {tuple(value.shape)}, model has {tuple(state[key].shape)}")
                state[key].copy_(value)
                used.add(key)
        missing = [k for k in state if k.endswith(("weight", "bias")) and k not in used
                   and not k.endswith(("bn.weight", "bn.bias"))]
        if missing:
            sys.exit(f"onnx_to_pt: no weights in {args.onnx} for {missing[:5]}")

    paths = sorted(p for p in Path(args.images).iterdir() if p.suffix.lower() in {".png", ".jpg", ".jpeg"})
    paths = paths[: args.max_images]
    if len(paths) < 8:
        sys.exit(f"onnx_to_pt: {args.images}: {len(paths)} images; need at least 8 for the statistics")
    batch = torch.from_numpy(np.stack([letterbox(p, h, w) for p in paths]))

    model.eval()
    sums = {}

    def hook(name):
        def record(_, __, out):
            z = out.double()
            sums[name] = (z.mean(dim=(0, 2, 3)), z.var(dim=(0, 2, 3), unbiased=False))
        return record

    handles = [m.conv.register_forward_hook(hook(n)) for n, m in convs.items()]
    with torch.no_grad():
        before = model(batch[:1])[0].numpy()
        model(batch)
    for handle in handles:
        handle.remove()
    with torch.no_grad():
        for name, m in convs.items():
            mean, var = (t.float() for t in sums[name])
            eps = m.bn.eps
            m.bn.weight.copy_(torch.sqrt(var + eps))
            m.bn.bias.add_(mean)
            m.bn.running_mean.copy_(mean)
            m.bn.running_var.copy_(var)
        after = model(batch[:1])[0].numpy()

    session = ort.InferenceSession(args.onnx, providers=["CPUExecutionProvider"])
    reference = session.run(None, {session.get_inputs()[0].name: batch[:1].numpy()})[0]
    for label, ours in (("folded", before), ("unfolded", after)):
        err = np.abs(ours - reference).max() / max(np.abs(reference).max(), 1e-9)
        print(f"onnx_to_pt: {label} network vs ONNX Runtime: max relative difference {err:.2e}")
        if err > 1e-3:
            sys.exit(f"onnx_to_pt: the rebuilt network does not reproduce {args.onnx}")

    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"model": model.float(), "train_args": {"model": args.model}, "epoch": -1,
                "recovered_from": str(args.onnx)}, out)
    print(f"onnx_to_pt: wrote {out} ({len(convs)} batch norms unfolded from {len(paths)} images)")


if __name__ == "__main__":
    main()
