#!/usr/bin/env python3
"""train_resume_check.py OUT_DIR — test-time check that train.py resumes exactly.

A session can end at any moment, so a training run must continue from its
checkpoint as if it had never stopped. This runs train.py on a tiny net and
a few photos (seconds, CPU, 2 threads) four ways, under OUT_DIR:

  straight/   N steps in one go                      (the reference)
  resumed/    N/2 steps, the process ends, then resumed to N
  other-seed/ N steps with another --seed             (the comparison must see it)
  from-h5/    --init-weights of straight/'s exported last-validated.pt, 0 steps

and requires: resumed == straight bit for bit (weights and Adam state);
other-seed != straight; from-h5 starts at straight's step with its weights
(to float rounding of the skip-scale fold). Prints one line per failure,
exits 1 on any. Needs torch, h5py, opencv and ../shared's photos.
"""
import os
import shutil
import subprocess
import sys

import torch

HERE = os.path.dirname(os.path.abspath(__file__))
STEPS = 6
COMMON = ["--widths", "8,8,8,8,16", "--patch", "64", "--batch", "2", "--max-images", "3", "--val-size", "2",
          "--val-every", "3", "--soft-prob", "0.5", "--threads", "2"]


def train(out, *extra):
    cmd = [sys.executable, os.path.join(HERE, "train.py"), "--out", out] + COMMON + list(extra)
    r = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    if r.returncode != 0:
        sys.exit("train_resume_check: %s failed:\n%s" % (" ".join(cmd), r.stdout[-2000:]))


def load(out):
    return torch.load(os.path.join(out, "ckpt.pt"), map_location="cpu")


def same_tensors(a, b, exact=True):
    if a.keys() != b.keys():
        return False
    for k in a:
        x, y = a[k], b[k]
        if isinstance(x, dict):
            if not same_tensors(x, y, exact):
                return False
        elif torch.is_tensor(x):
            if x.shape != y.shape:
                return False
            if exact and not torch.equal(x, y):
                return False
            if not exact and not torch.allclose(x, y, rtol=1e-5, atol=1e-7):
                return False
        elif x != y:
            return False
    return True


def main():
    root = sys.argv[1]
    shutil.rmtree(root, ignore_errors=True)
    os.makedirs(root)
    d = {k: os.path.join(root, k) for k in ["straight", "resumed", "other-seed", "from-h5"]}
    train(d["straight"], "--max-steps", str(STEPS))
    train(d["resumed"], "--max-steps", str(STEPS // 2))
    train(d["resumed"], "--max-steps", str(STEPS))
    train(d["other-seed"], "--max-steps", str(STEPS), "--seed", "2")
    # Exported the documented way: last-validated.pt (validated at the last
    # step, since STEPS is a multiple of --val-every) through convert_ckpt.py.
    s = load(d["straight"])
    h5 = os.path.join(root, "straight.h5")
    r = subprocess.run([sys.executable, os.path.join(HERE, "convert_ckpt.py"),
                        os.path.join(d["straight"], "last-validated.pt"), h5],
                       stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    if r.returncode != 0:
        sys.exit("train_resume_check: convert_ckpt.py failed: " + r.stdout)
    train(d["from-h5"], "--init-weights", h5, "--max-steps", str(STEPS))

    res, other, init = load(d["resumed"]), load(d["other-seed"]), load(d["from-h5"])
    bad = []
    if s["step"] != STEPS or res["step"] != STEPS:
        bad.append("steps: straight %d, resumed %d, expected %d" % (s["step"], res["step"], STEPS))
    if not same_tensors(s["model"], res["model"]):
        bad.append("resumed weights differ from the uninterrupted run's")
    if not same_tensors(s["opt"]["state"], res["opt"]["state"]):
        bad.append("resumed Adam state differs from the uninterrupted run's")
    if same_tensors(s["model"], other["model"]):
        bad.append("another seed gave the same weights: the comparison cannot see a difference")
    if init["step"] != STEPS or init["config"].get("init_step") != STEPS:
        bad.append("--init-weights started at step %d (init_step %s), expected %d"
                   % (init["step"], init["config"].get("init_step"), STEPS))
    if not same_tensors(s["model"], init["model"], exact=False):
        bad.append("--init-weights did not load the converted weights")
    for b in bad:
        print("train_resume_check: " + b)
    if not bad:
        print("train_resume_check: ok (resume bit-exact over %d steps; --init-weights continues at step %d)"
              % (STEPS, STEPS))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
