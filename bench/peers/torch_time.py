#!/usr/bin/env python3
"""PyTorch peer: torchvision raft_small / raft_large, random weights (seed 0),
torch.no_grad(), one warm-up then REPS timed frame pairs, median as one JSON
line. Reports which BLAS / LAPACK / OpenMP libraries this process actually
mapped (from /proc/self/maps), so the OpenBLAS variant selected with
LD_LIBRARY_PATH can be verified. Run by run_peers.py, one process per
measurement.

/usr/bin/python3 bench/peers/torch_time.py --model small --height 440 --width 1024 --iters 12 --threads 2 --reps 3
"""
import argparse
import json
import re
import statistics
import time

import numpy as np
import torch
from torchvision.models.optical_flow import raft_large, raft_small


def mapped_libs(pattern=r"blas|lapack|mkl|gomp|omp"):
    libs = set()
    with open("/proc/self/maps") as f:
        for line in f:
            parts = line.split()
            if len(parts) >= 6 and re.search(pattern, parts[5].rsplit("/", 1)[-1]):
                libs.add(parts[5])
    return sorted(libs)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", choices=["small", "large"], required=True)
    ap.add_argument("--height", type=int, default=440)
    ap.add_argument("--width", type=int, default=1024)
    ap.add_argument("--iters", type=int, default=12)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--input", help="raw uint8 (2, H, W, 3) frame pair (run_peers.py writes it); "
                                    "default: uniform random frames")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    model = (raft_small if a.model == "small" else raft_large)(weights=None).eval()
    if a.input:
        pair = np.fromfile(a.input, dtype=np.uint8).reshape(2, a.height, a.width, 3)
        # RAFT's normalisation, as the other engines do it: 2 * (x / 255) - 1.
        imgs = torch.from_numpy(pair.astype(np.float32)).permute(0, 3, 1, 2) / 255.0 * 2 - 1  # (2, 3, H, W)
        img1, img2 = imgs[0:1].contiguous(), imgs[1:2].contiguous()
    else:
        img1 = torch.rand(1, 3, a.height, a.width) * 2 - 1
        img2 = torch.roll(img1, shifts=(2, 3), dims=(2, 3))
    times = []
    with torch.no_grad():
        model(img1, img2, num_flow_updates=a.iters)  # warm-up
        for _ in range(a.reps):
            t0 = time.perf_counter()
            flow = model(img1, img2, num_flow_updates=a.iters)[-1]
            times.append(time.perf_counter() - t0)
    print(json.dumps({"engine": "pytorch", "model": "raft-" + a.model, "median_s": statistics.median(times),
                      "runs_s": times, "torch": torch.__version__, "threads": torch.get_num_threads(),
                      "libs": mapped_libs(), "flow_u00": float(flow[0, 0, 0, 0]),
                      "flow_mean_abs": float(flow.abs().mean())}), flush=True)


if __name__ == "__main__":
    main()
