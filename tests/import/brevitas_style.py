#!/usr/bin/env python3
"""A Brevitas-style QONNX graph of a small Mobile-URSONet, written with python3-onnx, and
its NumPy evaluation (QONNX semantics: quantize, then the graph, in float64).

The graph is what Brevitas' export_qonnx writes for a QuantConv2d / BatchNorm2d /
QuantReLU network: weight Quant nodes fed by float weight and scale initializers
(per-channel scales, a few per-tensor), unfused BatchNormalization, Relu (and a ReLU6 as
Clip) before unsigned activation Quants, signed Quants on the residual path, residual
Adds, Brevitas' node and tensor naming ("Quant_3", "onnx::Conv_41"). The quantizers sit
where spacequant's model has them (docs/import.md).

usage: brevitas_style.py OUT_DIR [--variant plain|cleanup|folded|zero-point|floor|per-channel-act]
writes OUT_DIR/model.onnx, images.npy [B,3,H,W] float32, codes.npy (the backbone's
output codes, float64), scale.txt (their scale), pos.npy, ori.npy (the heads, float64).
"""
import sys

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

W, H, IMG_W, BINS, BATCH = 0.35, 48, 64, 3, 3
ACT_BITS, SHARED_BITS, INPUT_BITS = 4, 5, 8


def make_divisible(v, d=8):
    n = max(d, int(v + d / 2) // d * d)
    return n + d if n < 0.9 * v else n


class Graph:
    def __init__(self, variant):
        self.variant = variant
        self.nodes, self.inits, self.n = [], [], 0
        self.rng = np.random.default_rng(7)
        self.values = {}  # numpy evaluation: tensor -> array

    def name(self, op):
        self.n += 1
        return f"{op}_{self.n}"

    def tensor(self, op):
        self.n += 1
        return f"onnx::{op}_{self.n}"

    def init(self, name, array):
        self.inits.append(numpy_helper.from_array(np.asarray(array, dtype=np.float32), name))
        self.values[name] = np.asarray(array, dtype=np.float32).astype(np.float64)
        return name

    def node(self, op, inputs, attrs=None, domain=""):
        name, out = self.name(op), self.tensor(op)
        self.nodes.append(helper.make_node(op, inputs, [out], name=name, domain=domain, **(attrs or {})))
        return out

    # QONNX Quant: y = clip(round(x / s) + z, lo, hi) - z) * s, round half to even.
    def quant(self, x, scale, bits, signed, narrow, prefix):
        s = self.init(prefix + ".scale", scale)
        z = self.init(prefix + ".zeropt", 1.0 if self.variant == "zero-point" else 0.0)
        b = self.init(prefix + ".bitwidth", float(bits))
        rounding = "FLOOR" if self.variant == "floor" else "ROUND"
        out = self.node("Quant", [x, s, z, b], {"signed": int(signed), "narrow": int(narrow), "rounding_mode": rounding},
                        domain="qonnx.custom_op.general")
        lo = (-(2 ** (bits - 1)) + (1 if narrow else 0)) if signed else 0
        hi = (2 ** (bits - 1) - 1) if signed else 2 ** bits - 1
        sv = self.values[s]
        self.values[out] = np.clip(np.round(self.values[x] / sv), lo, hi) * sv
        return out

    def act(self, x, bits, signed, prefix, clip6=False):
        if not signed:
            if clip6:
                lo, hi = self.init(prefix + ".clip_min", 0.0), self.init(prefix + ".clip_max", 6.0)
                y = self.node("Clip", [x, lo, hi])
                self.values[y] = np.clip(self.values[x], 0, 6)
            else:
                y = self.node("Relu", [x])
                self.values[y] = np.maximum(self.values[x], 0)
            x = y
        # A scale that keeps most values inside the range, as calibration would.
        v = self.values[x]
        top = np.percentile(np.abs(v), 99.5) + 1e-3
        levels = 2 ** (bits - 1) - 1 if signed else 2 ** bits - 1
        scale = np.float32(top / levels)
        if clip6:
            scale = np.float32(min(scale, 6.0 / levels))
        if self.variant == "per-channel-act" and prefix == "features.1.conv.0.2":
            scale = np.full((1, v.shape[1], 1, 1), scale, np.float32)
        return self.quant(x, scale, bits, signed, False, prefix + ".act_quant")

    def conv(self, x, cin, cout, k, stride, groups, bits, prefix, bias=False):
        w = self.rng.normal(0, np.sqrt(2.0 / (cin // groups * k * k)), (cout, cin // groups, k, k)).astype(np.float32)
        wname = self.init(prefix + ".weight", w)
        levels = 2 ** (bits - 1) - 1
        per_channel = np.abs(w).reshape(cout, -1).max(axis=1) / levels
        per_channel *= self.rng.uniform(0.7, 1.0, cout)  # learned scales clip the largest weights
        scale = (per_channel.reshape(cout, 1, 1, 1) if self.n % 7 else np.array(per_channel.mean())).astype(np.float32)
        wq = self.quant(wname, scale, bits, True, True, prefix + ".weight_quant")
        pad = k // 2
        inputs = [x, wq]
        if bias:  # batch norm folded into the conv, as Brevitas' export with a fused BN writes it
            inputs.append(self.init(prefix + ".bias", self.rng.normal(0, 0.2, cout)))
        y = self.node("Conv", inputs, {"kernel_shape": [k, k], "strides": [stride, stride], "pads": [pad] * 4,
                                       "group": groups, "dilations": [1, 1]})
        self.values[y] = conv2d(self.values[x], self.values[wq], stride, pad, groups)
        if bias:
            self.values[y] = self.values[y] + self.values[inputs[2]].reshape(1, -1, 1, 1)
        return y

    # conv -> BatchNormalization, or (variant folded) a conv with a bias.
    def conv_bn(self, x, cin, cout, k, stride, groups, bits, conv_prefix, bn_prefix):
        if self.variant == "folded":
            return self.conv(x, cin, cout, k, stride, groups, bits, conv_prefix, bias=True)
        return self.bn(self.conv(x, cin, cout, k, stride, groups, bits, conv_prefix), cout, bn_prefix)

    def bn(self, x, c, prefix):
        gamma = (self.rng.normal(0.6, 0.5, c)).astype(np.float32)
        beta = self.rng.normal(0, 0.2, c).astype(np.float32)
        v = self.values[x]
        mean = v.mean(axis=(0, 2, 3)).astype(np.float32)
        var = (v.var(axis=(0, 2, 3)) + 1e-3).astype(np.float32)
        names = [self.init(prefix + s, a) for s, a in
                 ((".weight", gamma), (".bias", beta), (".running_mean", mean), (".running_var", var))]
        y = self.node("BatchNormalization", [x] + names, {"epsilon": 1e-5})
        g, b, m, s2 = (self.values[n].reshape(1, -1, 1, 1) for n in names)
        self.values[y] = (v - m) / np.sqrt(s2 + np.float64(np.float32(1e-5))) * g + b
        return y

    def layer(self, x, cin, cout, k, stride, groups, bits, prefix):
        return self.conv_bn(x, cin, cout, k, stride, groups, bits, prefix + ".0", prefix + ".1")


def conv2d(x, w, stride, pad, groups):
    b, c, h, wd = x.shape
    oc, icg, k, _ = w.shape
    xp = np.pad(x, ((0, 0), (0, 0), (pad, pad), (pad, pad)))
    oh, ow = (h + 2 * pad - k) // stride + 1, (wd + 2 * pad - k) // stride + 1
    out = np.zeros((b, oc, oh, ow))
    ocg = oc // groups
    for g in range(groups):
        xs = xp[:, g * icg:(g + 1) * icg]
        ws = w[g * ocg:(g + 1) * ocg]
        for i in range(k):
            for j in range(k):
                patch = xs[:, :, i:i + stride * oh:stride, j:j + stride * ow:stride]
                out[:, g * ocg:(g + 1) * ocg] += np.einsum("bchw,oc->bohw", patch, ws[:, :, i, j])
    return out


def build(variant):
    g = Graph(variant)
    rng = np.random.default_rng(3)
    low = rng.normal(0, 1.5, (BATCH, 3, H // 8, IMG_W // 8))
    up = np.kron(low, np.ones((1, 1, 8, 8)))
    images = (np.round(255 / (1 + np.exp(-up))) / 255).astype(np.float32)
    batch = {"cleanup": 4, "plain": 1}.get(variant, 1)
    x = "global_in"
    g.values[x] = images.astype(np.float64)
    x = g.quant(x, np.float32(1 / 255), INPUT_BITS, False, False, "features.0.0.input_quant")
    c0 = make_divisible(32 * W)
    x = g.act(g.layer(x, 3, c0, 3, 2, 1, 8, "features.0"), ACT_BITS, False, "features.0.2")
    settings = [(1, 16, 1, 1), (6, 24, 2, 2), (6, 32, 3, 2), (6, 64, 4, 2), (6, 96, 3, 1), (6, 160, 3, 2), (6, 320, 1, 1)]
    blocks = []
    cin = c0
    for t, c, n, s in settings:
        for i in range(n):
            blocks.append((cin, make_divisible(c * W), t, s if i == 0 else 1))
            cin = make_divisible(c * W)
    pending = False  # x is already the next block's shared quantizer's output
    idx = 1
    bits_cycle = [3, 4, 6, 8, 5]
    act_cycle = [3, 4, 6, 8]  # activation bits vary layer by layer too
    for bi, (ci, co, t, s) in enumerate(blocks):
        b = bi + 1
        residual = s == 1 and ci == co
        xin = x if pending else g.act(x, SHARED_BITS, True, f"features.{b}.shared_quant")
        h, hidden = xin, ci * t
        li = 0
        if t != 1:
            h = g.act(g.layer(h, ci, hidden, 1, 1, 1, bits_cycle[idx % 5], f"features.{b}.conv.{li}"),
                      act_cycle[idx % 4], False, f"features.{b}.conv.{li}.2", clip6=(b == 4))
            idx, li = idx + 1, li + 1
        h = g.act(g.layer(h, hidden, hidden, 3, s, hidden, bits_cycle[idx % 5], f"features.{b}.conv.{li}"),
                  act_cycle[idx % 4], False, f"features.{b}.conv.{li}.2")
        idx, li = idx + 1, li + 1
        h = g.conv_bn(h, hidden, co, 1, 1, 1, bits_cycle[idx % 5], f"features.{b}.conv.{li}",
                      f"features.{b}.conv.{li + 1}")
        idx += 1
        if residual:
            # The block's shared quantizer again (its scale and bits), then the add.
            sname = [n for n in g.inits if n.name == f"features.{b}.shared_quant.act_quant.scale"][0].name
            hq = g.quant(h, np.float32(g.values[sname].item()), SHARED_BITS, True, False, f"features.{b}.proj_quant")
            x = g.node("Add", [xin, hq])
            g.values[x] = g.values[xin] + g.values[hq]
            pending = False
        else:
            nxt = f"features.{b + 1}.shared_quant" if bi + 1 < len(blocks) else "features.18.0.input_quant"
            x = g.act(h, SHARED_BITS, True, nxt)
            pending = True
    last = make_divisible(1280 * max(1.0, W))
    x = g.act(g.layer(x, cin, last, 1, 1, 1, 4, "features.18"), ACT_BITS, False, "features.18.2")
    out_scale = float(g.values[[n for n in g.inits if n.name == "features.18.2.act_quant.scale"][0].name].item())
    codes = g.values[x] / out_scale
    # Heads: GlobalAveragePool -> Flatten -> Gemm (position 3, orientation BINS^3).
    pool = g.node("GlobalAveragePool", [x])
    g.values[pool] = g.values[x].mean(axis=(2, 3), keepdims=True)
    flat = g.node("Flatten", [pool], {"axis": 1})
    g.values[flat] = g.values[pool].reshape(BATCH, -1)
    heads = {}
    for head, out in (("pos", 3), ("ori", BINS ** 3)):
        wt = g.init(f"{head}.weight", rng.normal(0, 0.05, (out, last)))
        bs = g.init(f"{head}.bias", rng.normal(0, 0.1, out))
        y = g.node("Gemm", [flat, wt, bs], {"transB": 1})
        heads[head] = (y, g.values[flat] @ g.values[wt].T + g.values[bs])
    inp = helper.make_tensor_value_info("global_in", TensorProto.FLOAT,
                                        ["N" if variant == "cleanup" else batch, 3, H, IMG_W])
    outs = [helper.make_tensor_value_info(heads[k][0], TensorProto.FLOAT, None) for k in ("ori", "pos")]
    graph = helper.make_graph(g.nodes, "torch_jit", [inp], outs, g.inits)
    if variant == "cleanup":
        cleanup(graph)
    model = helper.make_model(graph, producer_name="pytorch", opset_imports=[helper.make_opsetid("", 13)])
    return model, images, codes, out_scale, heads["pos"][1], heads["ori"][1]


def cleanup(graph):
    """What qonnx's cleanup-style rewrites do to names and constants: every node and
    tensor renamed, some initializers turned into Constant nodes, Identity nodes in between."""
    rename = {}
    for i, n in enumerate(graph.node):
        n.name = f"n{i}_{n.op_type}"
        for o in n.output:
            rename.setdefault(o, f"t{len(rename)}")
    for i, t in enumerate(graph.initializer):
        rename.setdefault(t.name, f"c{i}")
    for n in graph.node:
        n.input[:] = [rename.get(x, x) for x in n.input]
        n.output[:] = [rename.get(x, x) for x in n.output]
    for t in graph.initializer:
        t.name = rename[t.name]
    for v in graph.output:
        v.name = rename[v.name]
    # Every BatchNormalization's mean as a Constant node; an Identity before every Add's first input.
    consts = []
    for n in graph.node:
        if n.op_type == "BatchNormalization":
            init = [t for t in graph.initializer if t.name == n.input[3]][0]
            consts.append(helper.make_node("Constant", [], [init.name], name=f"const_{init.name}", value=init))
            graph.initializer.remove(init)
    nodes = list(graph.node)
    extra = []
    for n in nodes:
        if n.op_type == "Add":
            ident = helper.make_node("Identity", [n.input[0]], [n.input[0] + "_id"], name=f"id_{n.name}")
            n.input[0] = n.input[0] + "_id"
            extra.append(ident)
    del graph.node[:]
    graph.node.extend(consts + extra + nodes)  # ONNX wants topological order: Identity's inputs come before
    order = topological(graph)
    del graph.node[:]
    graph.node.extend(order)


def topological(graph):
    produced = {t.name for t in graph.initializer} | {i.name for i in graph.input}
    pending, out = list(graph.node), []
    while pending:
        for n in pending:
            if all(x in produced or x == "" for x in n.input):
                out.append(n)
                produced.update(n.output)
                pending.remove(n)
                break
        else:
            raise RuntimeError("graph has a cycle")
    return out


def main():
    out = sys.argv[1]
    variant = sys.argv[3] if len(sys.argv) > 3 and sys.argv[2] == "--variant" else "plain"
    model, images, codes, scale, pos, ori = build(variant)
    onnx.save(model, f"{out}/model.onnx")
    np.save(f"{out}/images.npy", images)
    np.save(f"{out}/codes.npy", codes)
    np.save(f"{out}/pos.npy", pos)
    np.save(f"{out}/ori.npy", ori)
    with open(f"{out}/scale.txt", "w") as f:
        f.write(repr(scale))


if __name__ == "__main__":
    main()
