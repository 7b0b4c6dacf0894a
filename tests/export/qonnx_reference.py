#!/usr/bin/env python3
"""An independent QONNX interpreter (NumPy) for the export tests.

usage: qonnx_reference.py MODEL.onnx INPUT.npy OUT_DIR

Runs onnx.checker.check_model on MODEL, then executes it on INPUT with QONNX semantics
(Quant, BipolarQuant from qonnx.custom_op.general; Conv, BatchNormalization, Relu, Add,
GlobalAveragePool, Flatten, Gemm from ONNX opset 11) and writes each graph output to
OUT_DIR/<name>.npy. Written from the QONNX and ONNX operator specifications, not from
spacequant's code, so the C++ exporter is checked against the format's meaning.
"""
import sys

import numpy as np
import onnx
from onnx import numpy_helper

QONNX = "qonnx.custom_op.general"


def attrs(node):
    return {a.name: onnx.helper.get_attribute_value(a) for a in node.attribute}


def quant(x, scale, zeropt, bitwidth, signed, narrow, rounding_mode):
    assert rounding_mode == b"ROUND" or rounding_mode == "ROUND", rounding_mode
    b = int(bitwidth)
    if signed:
        lo, hi = -(2 ** (b - 1)) + int(narrow), 2 ** (b - 1) - 1
    else:
        lo, hi = 0, 2 ** b - 1 - int(narrow)
    y = x / scale + zeropt
    y = np.round(np.clip(y, lo, hi))  # np.round: half to even, QONNX's ROUND
    return ((y - zeropt) * scale).astype(np.float32)


def conv(x, w, strides, pads, group):
    n, c, h, wd = x.shape
    oc, icg, kh, kw = w.shape
    s, p = strides[0], pads[0]
    xp = np.pad(x.astype(np.float64), ((0, 0), (0, 0), (p, p), (p, p)))
    oh, ow = (h + 2 * p - kh) // s + 1, (wd + 2 * p - kw) // s + 1
    cols = np.empty((n, c, kh, kw, oh, ow))
    for i in range(kh):
        for j in range(kw):
            cols[:, :, i, j] = xp[:, :, i:i + s * oh:s, j:j + s * ow:s]
    w = w.astype(np.float64)
    if group == 1:
        y = np.tensordot(w, cols, axes=([1, 2, 3], [1, 2, 3])).transpose(1, 0, 2, 3)
    else:
        assert group == c == oc and icg == 1, "only plain and depthwise convolutions"
        y = np.einsum("nckluv,ckl->ncuv", cols, w[:, 0])
    return y.astype(np.float32)


def run(model, x):
    env = {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}
    env[model.graph.input[0].name] = x
    for node in model.graph.node:
        a = attrs(node)
        i = [env[name] for name in node.input]
        op = (node.domain, node.op_type)
        if op == (QONNX, "Quant"):
            y = quant(i[0], i[1], i[2], i[3], a["signed"], a["narrow"], a["rounding_mode"])
        elif op == (QONNX, "BipolarQuant"):
            y = (np.where(i[0] >= 0, 1.0, -1.0) * i[1]).astype(np.float32)
        elif op == ("", "Conv"):
            assert list(a.get("dilations", [1, 1])) == [1, 1]
            y = conv(i[0], i[1], a["strides"], a["pads"], a.get("group", 1))
        elif op == ("", "BatchNormalization"):
            sh = (1, -1, 1, 1)
            y = ((i[0] - i[3].reshape(sh)) / np.sqrt(i[4].reshape(sh) + a["epsilon"]) * i[1].reshape(sh)
                 + i[2].reshape(sh)).astype(np.float32)
        elif op == ("", "Relu"):
            y = np.maximum(i[0], 0)
        elif op == ("", "Add"):
            y = i[0] + i[1]
        elif op == ("", "GlobalAveragePool"):
            y = i[0].mean(axis=(2, 3), keepdims=True, dtype=np.float64).astype(np.float32)
        elif op == ("", "Flatten"):
            y = i[0].reshape(i[0].shape[0], -1)
        elif op == ("", "Gemm"):
            assert a.get("transB", 0) == 1 and a.get("transA", 0) == 0
            y = (i[0].astype(np.float64) @ i[1].T.astype(np.float64) + i[2]).astype(np.float32)
        else:
            raise SystemExit(f"unsupported op {op} in node {node.name}")
        env[node.output[0]] = y
    return {o.name: env[o.name] for o in model.graph.output}


def main():
    model_path, input_path, out_dir = sys.argv[1:4]
    model = onnx.load(model_path)
    onnx.checker.check_model(model)
    domains = {o.domain: o.version for o in model.opset_import}
    assert domains.get("") == 11 and QONNX in domains, domains
    for name, y in run(model, np.load(input_path)).items():
        np.save(f"{out_dir}/{name}.npy", y)
    print("ok", ", ".join(o.name for o in model.graph.output))


if __name__ == "__main__":
    main()
