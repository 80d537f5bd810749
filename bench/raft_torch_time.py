#!/usr/bin/env python3
"""PyTorch baseline for bench_raft: torchvision raft_small / raft_large at
440x1024, 12 iterations, random weights (speed does not depend on values),
torch.no_grad(), median of N runs after one warm-up, for each thread count.

/usr/bin/python3 bench/raft_torch_time.py [--models small,large] [--threads 1,2] [--reps 3]
Prints one JSON line per (model, threads).
"""
import argparse
import json
import statistics
import time

import torch
from torchvision.models.optical_flow import raft_large, raft_small


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--models", default="small,large")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--reps", type=int, default=3)
    a = ap.parse_args()
    torch.manual_seed(0)
    img1 = torch.rand(1, 3, 440, 1024) * 2 - 1
    img2 = torch.roll(img1, shifts=(2, 3), dims=(2, 3))
    for name in a.models.split(","):
        model = (raft_small if name == "small" else raft_large)(weights=None).eval()
        for t in (int(x) for x in a.threads.split(",")):
            torch.set_num_threads(t)
            times = []
            with torch.no_grad():
                model(img1, img2, num_flow_updates=12)  # warm-up
                for _ in range(a.reps):
                    t0 = time.perf_counter()
                    model(img1, img2, num_flow_updates=12)
                    times.append(time.perf_counter() - t0)
            print(json.dumps({"model": "raft_" + name, "size": "440x1024", "iters": 12, "threads": t,
                              "median_s": statistics.median(times), "runs_s": times,
                              "torch": torch.__version__}), flush=True)


if __name__ == "__main__":
    main()
