#!/usr/bin/env python3
"""Export torchvision's raft_small / raft_large (random weights, seed 0) to
ONNX for the ONNX Runtime peer: fixed input size, the 12 update iterations
unrolled by tracing, opset 16 (grid_sample first appears there), only the
final upsampled flow as output.

/usr/bin/python3 bench/peers/export_onnx.py --model small --height 440 --width 1024 --iters 12 --out X.onnx

Benchmark tooling only: nothing in shutterscope uses this file.
"""
import argparse
import os
import time

import torch
from torchvision.models.optical_flow import raft_large, raft_small


class LastFlow(torch.nn.Module):
    """torchvision returns every iteration's flow; inference wants the last."""

    def __init__(self, model, iters):
        super().__init__()
        self.model = model
        self.iters = iters

    def forward(self, img1, img2):
        return self.model(img1, img2, num_flow_updates=self.iters)[-1]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", choices=["small", "large"], required=True)
    ap.add_argument("--height", type=int, default=440)
    ap.add_argument("--width", type=int, default=1024)
    ap.add_argument("--iters", type=int, default=12)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    torch.set_num_threads(2)
    torch.manual_seed(0)
    net = (raft_small if a.model == "small" else raft_large)(weights=None).eval()
    wrapped = LastFlow(net, a.iters).eval()
    img1 = torch.rand(1, 3, a.height, a.width) * 2 - 1
    img2 = torch.roll(img1, shifts=(2, 3), dims=(2, 3))
    tmp = a.out + ".tmp"
    t0 = time.perf_counter()
    with torch.no_grad():
        torch.onnx.export(wrapped, (img1, img2), tmp, opset_version=16,
                          input_names=["image1", "image2"], output_names=["flow"],
                          do_constant_folding=True)
    os.replace(tmp, a.out)  # atomic: a half-written model never looks valid
    print(f"exported {a.out} ({os.path.getsize(a.out) / 2**20:.1f} MiB) in {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
