#!/usr/bin/env python3
"""The localisation chain's int8 detector: the shipped float model, statically quantised.

ONNX Runtime's static quantisation (QDQ: weights int8 per output channel, activations uint8
per tensor), calibrated on rendered tabletop scenes of a training data set's seeds (never the
validation or held-out seeds), with the percentile method (each activation's range from its
0.001st to its 99.999th percentile). The head's decoding after the last convolution (the box distribution's
softmax and its fixed-weight convolution, the box arithmetic, the class sigmoid) stays in
float: it is cheap, and its outputs are the box edges the chain measures with.

The input is letterboxed as `Letterbox::tensor` does (src/perception/detect/letterbox.rs):
block means down to the input's width, grey padding (114) above and below, values / 255.

    .deps/train-venv/bin/python tools/quantize_model.py --model models/shapes_yolov8n.onnx \
        --images 'out/quant_calib/*/left.png' 'out/quant_calib/*/right.png' \
        --out models/shapes_yolov8n_int8.onnx
"""

import argparse
import glob
import os
import sys
import tempfile

import numpy as np
import onnx
from onnxruntime.quantization import (
    CalibrationDataReader,
    CalibrationMethod,
    QuantFormat,
    QuantType,
    quantize_static,
)
from onnxruntime.quantization.shape_inference import quant_pre_process
from PIL import Image

PAD_GREY = 114


def letterboxed(path, input_h, input_w):
    """The model's input for one image, as the Rust letterbox makes it."""
    image = np.asarray(Image.open(path).convert("RGB"), dtype=np.float32)
    h, w, _ = image.shape
    if w % input_w != 0 or (h * input_w) % w != 0:
        sys.exit(f"{path}: {w}x{h} does not scale to {input_w} px wide by a whole factor")
    k = w // input_w
    scaled_h = h // k
    if scaled_h > input_h or h % k != 0:
        sys.exit(f"{path}: {w}x{h} at 1/{k} does not fit {input_w}x{input_h}")
    scaled = image.reshape(scaled_h, k, input_w, k, 3).mean(axis=(1, 3))
    out = np.full((3, input_h, input_w), PAD_GREY / 255.0, dtype=np.float32)
    top = (input_h - scaled_h) // 2
    out[:, top : top + scaled_h, :] = scaled.transpose(2, 0, 1) / 255.0
    return out[None]


class Images(CalibrationDataReader):
    def __init__(self, files, name, input_h, input_w):
        self.files = iter(files)
        self.name = name
        self.size = (input_h, input_w)

    def get_next(self):
        path = next(self.files, None)
        return None if path is None else {self.name: letterboxed(path, *self.size)}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", required=True, help="the float ONNX model")
    parser.add_argument("--images", nargs="+", required=True, help="calibration image globs")
    parser.add_argument("--out", required=True, help="where to write the int8 model")
    args = parser.parse_args()

    files = sorted(f for pattern in args.images for f in glob.glob(pattern))
    if not files:
        sys.exit(f"no calibration images match {args.images}")
    model = onnx.load(args.model)
    graph_input = model.graph.input[0]
    dims = [d.dim_value for d in graph_input.type.tensor_type.shape.dim]
    if len(dims) != 4 or dims[1] != 3 or dims[2] <= 0 or dims[3] <= 0:
        sys.exit(f"{args.model}: input {graph_input.name} is {dims}, expected [1, 3, H, W]")
    input_h, input_w = dims[2], dims[3]

    with tempfile.TemporaryDirectory() as tmp:
        prepared = os.path.join(tmp, "prepared.onnx")
        quant_pre_process(args.model, prepared)
        nodes = list(onnx.load(prepared).graph.node)
        last_conv = max(i for i, n in enumerate(nodes) if n.op_type == "Conv")
        keep_float = [n.name for n in nodes[last_conv + 1 :] if n.op_type != "Conv"]
        keep_float += [n.name for n in nodes if "dfl" in n.name.lower()]
        quantize_static(
            prepared,
            args.out,
            Images(files, graph_input.name, input_h, input_w),
            quant_format=QuantFormat.QDQ,
            activation_type=QuantType.QUInt8,
            weight_type=QuantType.QInt8,
            per_channel=True,
            calibrate_method=CalibrationMethod.Percentile,
            nodes_to_exclude=keep_float,
        )
    quantised = onnx.load(args.out)
    print(
        f"wrote {args.out}: {len(files)} calibration images, {len(keep_float)} of "
        f"{len(nodes)} nodes kept in float, IR version {quantised.ir_version}"
    )


if __name__ == "__main__":
    main()
