"""Reference data from PyTorch/torchvision for tests/models (run by test_models).

usage: torch_reference.py OUT_DIR

Writes into OUT_DIR:
  layers.json      the 52 convolutions of torchvision's mobilenet_v2().features, seen by
                   forward hooks in call order, for several widths and input sizes
  names.json       parameter / buffer names and shapes of a Python Mobile-URSONet
  ursonet.pt       state dict of a Mobile-URSONet (width 0.75, 4 bins) with random
                   weights and batch-norm statistics; ursonet_ref.pt its eval outputs
  ursonet_ckpt.pt  the same state dict wrapped in a training checkpoint dict
  backbone.pt      torchvision mobilenet_v2 state dict (features + classifier);
                   backbone_ref.pt the eval output of its features
  tensors.pt / tensors_p4.pt   dtypes, views, offsets (pickle protocol 2 and 4)
  bad_*.pt         state dicts with an unknown, a missing and a mis-shaped key
"""
import copy
import json
import os
import sys

import torch
import torch.nn as nn
import torchvision


class MobileURSONet(nn.Module):
    def __init__(self, width_mult, ori_bins):
        super().__init__()
        self.features = torchvision.models.mobilenet_v2(width_mult=width_mult).features
        c = self.features[-1][0].out_channels
        self.pos = nn.Sequential(nn.Linear(c, 3))
        self.ori = nn.Sequential(nn.Dropout(0.2), nn.Linear(c, ori_bins ** 3))

    def forward(self, x):
        f = nn.functional.adaptive_avg_pool2d(self.features(x), 1).flatten(1)
        return self.ori(f), self.pos(f)


def layer_rows(width_mult, h, w):
    features = torchvision.models.mobilenet_v2(width_mult=width_mult).features.eval()
    modules = dict(features.named_modules())
    residual_blocks = {
        name for name, m in modules.items()
        if type(m).__name__ == "InvertedResidual" and m.use_res_connect
    }
    rows = []

    def hook(name):
        def fn(conv, inp, out):
            parent, idx = name.rsplit(".", 1)
            bn = modules[parent + "." + str(int(idx) + 1)]
            assert isinstance(bn, nn.BatchNorm2d), name
            block = name.split(".")[0]
            if conv.groups > 1:
                role = "depthwise"
            elif name == "0.0":
                role = "first"
            elif block == str(len(features) - 1):
                role = "last"
            elif parent.endswith("conv"):
                role = "project"
            else:
                role = "expand"
            k = conv.kernel_size[0]
            params = conv.weight.numel()
            bn_params = bn.weight.numel() + bn.bias.numel()
            macs = conv.weight.numel() * out.shape[2] * out.shape[3]
            rows.append({
                "name": "features." + name, "bn_name": "features." + parent + "." + str(int(idx) + 1),
                "role": role, "cin": conv.in_channels, "cout": conv.out_channels, "k": k,
                "stride": conv.stride[0], "groups": conv.groups, "padding": conv.padding[0],
                "out_h": out.shape[2], "out_w": out.shape[3], "params": params, "bn_params": bn_params, "macs": macs,
                "residual": role == "project" and block in residual_blocks,
            })
        return fn

    for name, m in features.named_modules():
        if isinstance(m, nn.Conv2d):
            m.register_forward_hook(hook(name))
    with torch.no_grad():
        features(torch.zeros(1, 3, h, w))
    total = sum(p.numel() for p in features.parameters())
    return {"width_mult": width_mult, "h": h, "w": w, "layers": rows, "features_params": total}


def randomize(model, gen):
    """Random weights and batch-norm statistics, so that a wrong copy shows."""
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, nn.BatchNorm2d):
                m.weight.uniform_(0.5, 1.5, generator=gen)
                m.bias.normal_(0.0, 0.1, generator=gen)
                m.running_mean.normal_(0.0, 0.1, generator=gen)
                m.running_var.uniform_(0.5, 1.5, generator=gen)
                m.num_batches_tracked.fill_(7)
            elif isinstance(m, nn.Linear):
                m.weight.normal_(0.0, 0.05, generator=gen)
                m.bias.normal_(0.0, 0.1, generator=gen)


def main():
    out = sys.argv[1]
    os.makedirs(out, exist_ok=True)
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(1)

    configs = [(1.0, 240, 240), (1.0, 128, 96), (0.5, 240, 240), (1.4, 97, 131), (0.35, 33, 40)]
    with open(os.path.join(out, "layers.json"), "w") as f:
        json.dump([layer_rows(*c) for c in configs], f)

    m = MobileURSONet(1.0, 16)
    names = {
        "params": {k: list(v.shape) for k, v in m.named_parameters()},
        "buffers": {k: list(v.shape) for k, v in m.named_buffers()},
    }
    with open(os.path.join(out, "names.json"), "w") as f:
        json.dump(names, f)

    # A whole Mobile-URSONet at width 0.75, 4 bins; input 2 x 3 x 96 x 80.
    m = MobileURSONet(0.75, 4)
    randomize(m, gen)
    m.train()
    with torch.no_grad():  # a few training-mode forwards move the running stats too
        for _ in range(2):
            m(torch.rand(2, 3, 96, 80, generator=gen))
    m.eval()
    x = torch.rand(2, 3, 96, 80, generator=gen)
    with torch.no_grad():
        ori, pos = m(x)
        feats = m.features(x)
    sd = copy.deepcopy(m.state_dict())  # state_dict() shares storage with the live model
    torch.save(sd, os.path.join(out, "ursonet.pt"))
    torch.save({"input": x, "ori": ori, "pos": pos, "features": feats},
               os.path.join(out, "ursonet_ref.pt"))
    opt = torch.optim.SGD(m.parameters(), lr=0.1, momentum=0.9)
    m.train()
    o, p = m(x)
    (o.sum() + p.sum()).backward()
    opt.step()
    m.load_state_dict(sd)  # the wrapped weights are the reference ones
    torch.save({"epoch": 3, "best": 0.25, "model": m.state_dict(), "optimizer": opt.state_dict(),
                "tags": ["a", "b"], "flag": None},
               os.path.join(out, "ursonet_ckpt.pt"))

    bad = dict(sd)
    bad["features.99.weight"] = torch.zeros(3)
    torch.save(bad, os.path.join(out, "bad_unknown.pt"))
    bad = dict(sd)
    del bad["ori.1.bias"]
    torch.save(bad, os.path.join(out, "bad_missing.pt"))
    bad = dict(sd)
    bad["pos.0.weight"] = torch.zeros(4, sd["pos.0.weight"].shape[1])
    torch.save(bad, os.path.join(out, "bad_shape.pt"))

    # torchvision's ImageNet-style file: features + classifier, width 1.0.
    tv = torchvision.models.mobilenet_v2()
    randomize(tv, gen)
    tv.eval()
    xb = torch.rand(1, 3, 64, 64, generator=gen)
    with torch.no_grad():
        fb = tv.features(xb)
    torch.save(tv.state_dict(), os.path.join(out, "backbone.pt"))
    torch.save({"input": xb, "features": fb}, os.path.join(out, "backbone_ref.pt"))

    base = torch.arange(12, dtype=torch.float32).reshape(3, 4)
    tensors = {
        "base": base,
        "transposed": base.t(),               # strides (1, 4)
        "window": base[1:, 1:3],              # storage offset 5, strides (4, 1)
        "f64": torch.arange(6, dtype=torch.float64).reshape(2, 3) / 4,
        "i64": torch.tensor([1, -2, 30000000000]),
        "i32": torch.tensor([7, -8], dtype=torch.int32),
        "u8": torch.tensor([0, 255], dtype=torch.uint8),
        "scalar": torch.tensor(3.5),
        "empty": torch.zeros(0, 3),
        "flag": torch.tensor([True, False]),
    }
    torch.save(tensors, os.path.join(out, "tensors.pt"))
    torch.save(tensors, os.path.join(out, "tensors_p4.pt"), pickle_protocol=4)
    with open(os.path.join(out, "done"), "w") as f:
        f.write("ok\n")


if __name__ == "__main__":
    main()
