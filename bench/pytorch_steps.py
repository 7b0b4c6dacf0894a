#!/usr/bin/python3
"""PyTorch reference for `spacequant bench train-step|infer` (bench/compare.sh).

Run with the system Python (Debian's python3-torch 1.13, python3-torchvision):

  /usr/bin/python3 bench/pytorch_steps.py --what train-step --bits float \
      --batch 8 --image-size 240x240 --threads 2 --warmup 2 --steps 10 --ori-bins 16 [--width-mult 1.0]

prints ONE JSON line with the keys of the C++ benchmark:
{"what", "bits", "engine": "pytorch", "batch", "image_size", "threads", "steps",
 "median_s", "min_s", "max_s", "images_per_s", "peak_rss_mb"}.

Model: torchvision's MobileNetV2 `features` (1280 output channels), global average
pooling, flatten, heads pos = Linear(1280, 3) and ori = Linear(1280, ori_bins**3)
(no dropout), like Mobile-URSONet in src/models/ursonet.h.

train-step: model.train(), images = torch.rand(B, 3, H, W); loss = soft-label cross
entropy over all ori_bins**3 logits (targets: random softmax distributions) + mean
relative position error |p - t| / |t| (t = rand + (0, 0, 5), as the C++ bench); then
zero_grad, backward, SGD(lr 0.01, momentum 0.9) step. Each full step is timed with
time.perf_counter after the warm-up steps. (The C++ loss restricts the CE to the usable
bins; the cost difference is negligible next to the backbone.)

infer: model.eval() under torch.no_grad(), forward of the batch (both heads).

--bits qat: PyTorch eager-mode QAT (torch.ao.quantization, torch 1.13, CPU), applied
to the BACKBONE ONLY; the pooling and both heads stay Float32 (as in spacequant, whose
heads stay Float32). Exactly what is quantized:
  * The backbone is torchvision.models.quantization.mobilenet_v2(quantize=False)
    .features: the same architecture, layer names and parameter shapes as
    torchvision.models.mobilenet_v2().features, except ReLU6 -> ReLU (as spacequant's
    quantized backbone, which folds ReLU into its unsigned quantizer) and the residual
    add done by a FloatFunctional (so the add output is observed/fake-quantized;
    with the plain torchvision block `x + conv(x)` is an untracked Python op).
  * It is wrapped as QuantStub -> features -> DeQuantStub, qconfig =
    get_default_qat_qconfig('fbgemm'), then prepare_qat(inplace=True):
      - every Conv2d (52) becomes torch.ao.nn.qat.Conv2d: weight fake quantization
        (per-channel symmetric int8, MovingAveragePerChannelMinMaxObserver) and
        fake quantization of its output (per-tensor affine quint8 0..127, i.e.
        reduce_range, MovingAverageMinMaxObserver);
      - every BatchNorm2d (52) gets the same output activation fake quantization;
      - QuantStub fake-quantizes the input pixels, and each FloatFunctional residual
        add (10 used) its output;
      - ReLU is not in PyTorch's qconfig propagation list and gets none (its input,
        the BN output, is already fake-quantized).
      All of them are torch 1.13's FusedMovingAvgObsFakeQuantize (observer and fake
      quant in one kernel), 174 modules in all (17 adds are wrapped, 10 are called).
    Conv, BN and ReLU are NOT fused (default); BN stays its own float layer, as
    spacequant keeps it during QAT. With --qat-fuse, torchvision's fuse_model(is_qat=True)
    is run first (ConvBnReLU2d / ConvBn2d QAT modules with BN folded into the
    fake-quantized weight, observers only after the fused ReLU / BN) - this is
    torchvision's own QAT recipe, reported as bits "qat-fused".
  Observers stay enabled (as during real QAT: min/max tracking each step).
  Bit widths are PyTorch's fixed 8 bits; PyTorch has no mixed-precision "paper"
  config, so it is compared against spacequant's --bits paper/int8 only as
  "cost of QAT relative to its own float step".

torch.set_num_threads(threads) (--threads 0: PyTorch's own default); peak_rss_mb = getrusage(RUSAGE_SELF).ru_maxrss / 1024.
"""

import argparse
import json
import os
import resource
import statistics
import sys
import time
import warnings

import torch
import torch.nn as nn
import torch.nn.functional as F


class URSONet(nn.Module):
    def __init__(self, features, ori_bins):
        super().__init__()
        self.features = features  # torchvision features, or Backbone (QAT)
        self.pos = nn.Linear(1280, 3)
        self.ori = nn.Linear(1280, ori_bins ** 3)

    def forward(self, x):
        x = F.adaptive_avg_pool2d(self.features(x), 1).flatten(1)
        return self.ori(x), self.pos(x)


class Backbone(nn.Module):
    """QuantStub -> features -> DeQuantStub as one module, so that prepare_qat sees the
    stubs and the features under one qconfig while the heads keep qconfig None."""

    def __init__(self, features):
        super().__init__()
        self.quant = torch.ao.quantization.QuantStub()
        self.features = features
        self.dequant = torch.ao.quantization.DeQuantStub()

    def forward(self, x):
        return self.dequant(self.features(self.quant(x)))


def build_model(bits, ori_bins, fuse, width_mult=1.0):
    import torchvision
    if bits == "float":
        features = torchvision.models.mobilenet_v2(weights=None, width_mult=width_mult).features
        return URSONet(features, ori_bins)
    # bits == "qat"
    from torchvision.models.quantization import mobilenet_v2 as qmobilenet_v2
    qnet = qmobilenet_v2(weights=None, quantize=False, width_mult=width_mult)
    if fuse:
        qnet.train()
        qnet.fuse_model(is_qat=True)  # fuses in features (and nothing in the classifier)
    backbone = Backbone(qnet.features)
    model = URSONet(backbone, ori_bins)
    backbone.qconfig = torch.ao.quantization.get_default_qat_qconfig("fbgemm")
    model.train()
    torch.ao.quantization.prepare_qat(backbone, inplace=True)
    return model


def parse_size(s):
    try:
        h, w = s.lower().split("x")
        return int(h), int(w)
    except ValueError:
        sys.exit("pytorch_steps.py: --image-size must be HxW, got '%s'" % s)


def main():
    # get_default_qat_qconfig('fbgemm') uses reduce_range, which torch 1.13 warns about.
    warnings.filterwarnings("ignore", message="Please use quant_min and quant_max")
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--what", choices=["train-step", "infer"], required=True)
    p.add_argument("--bits", choices=["float", "qat"], default="float")
    p.add_argument("--qat-fuse", action="store_true",
                   help="--bits qat: fuse Conv+BN(+ReLU) first (torchvision's QAT recipe)")
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--image-size", default="240x240")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--warmup", type=int, default=2)
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--ori-bins", type=int, default=16)
    p.add_argument("--width-mult", type=float, default=1.0,
                   help="MobileNetV2 width multiplier (the heads keep 1280 inputs, as torchvision's)")
    a = p.parse_args()
    if a.steps < 1 or a.batch < 1 or a.warmup < 0 or a.ori_bins < 1:
        sys.exit("pytorch_steps.py: --steps, --batch, --ori-bins must be >= 1, --warmup >= 0")
    if a.qat_fuse and a.bits != "qat":
        sys.exit("pytorch_steps.py: --qat-fuse needs --bits qat")
    h, w = parse_size(a.image_size)

    if a.threads > 0:
        torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    model = build_model(a.bits, a.ori_bins, a.qat_fuse, a.width_mult)
    images = torch.rand(a.batch, 3, h, w)

    if a.what == "train-step":
        model.train()
        nbins = a.ori_bins ** 3
        labels = torch.softmax(torch.randn(a.batch, nbins) * 3.0, dim=1)
        t = torch.rand(a.batch, 3) + torch.tensor([0.0, 0.0, 5.0])
        opt = torch.optim.SGD(model.parameters(), lr=0.01, momentum=0.9)

        def step():
            logits, pos = model(images)
            ce = -(labels * F.log_softmax(logits, dim=1)).sum(dim=1).mean()
            pos_err = ((pos - t).norm(dim=1) / t.norm(dim=1)).mean()
            loss = ce + pos_err
            opt.zero_grad()
            loss.backward()
            opt.step()
    else:
        model.eval()

        def step():
            with torch.no_grad():
                model(images)

    for _ in range(a.warmup):
        step()
    times = []
    for _ in range(a.steps):
        t0 = time.perf_counter()
        step()
        times.append(time.perf_counter() - t0)

    median = statistics.median(times)
    out = {
        "what": a.what,
        "bits": "qat-fused" if a.qat_fuse else a.bits,
        "engine": "pytorch",
        "batch": a.batch,
        "image_size": "%dx%d" % (h, w),
        "threads": torch.get_num_threads(),
        "steps": a.steps,
        "median_s": median,
        "min_s": min(times),
        "max_s": max(times),
        "images_per_s": a.batch / median,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        # compare.sh preloads the allocator spacequant links, so both run on the same malloc
        "allocator": "tcmalloc (LD_PRELOAD)" if "tcmalloc" in os.environ.get("LD_PRELOAD", "") else "glibc malloc",
    }
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
