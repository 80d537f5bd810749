"""The held-out evaluation set of the blur-length model, for the accuracy
gate (tests/test_blur_length_accuracy.cpp) and docs/RESULTS.md.

Renders crops of the bsds500-test photos (never used in training) with the
training renderer's physics (render.py), uniform blur of known length L
along a random direction, at L in LENGTHS, plus motionless crops (L = 0).
The C++ engine resamples and measures them itself; this file holds only
pixels and geometry:
  rgb (n_crops, 112, 112, 3) uint8; cx, cy, theta, length (n_samples,)
  float32; crop (n_samples,) float32 index of the crop of each sample.
The direction is exact (theta = the true blur direction): the gate measures
the length model, not the flow.

  /usr/bin/python3 weights-tools/blurlength/make_eval_set.py OUT.h5 [--per-length N] [--seed S]
"""
import argparse
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(HERE, ".."))
import h5_writer  # noqa: E402
import render  # noqa: E402
import synth  # noqa: E402

LENGTHS = [0.0, 1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 10.0, 12.0, 14.0, 16.0]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--per-length", type=int, default=96, help="samples per length (4 per crop)")
    ap.add_argument("--seed", type=int, default=777)
    args = ap.parse_args()
    import cv2
    cv2.setNumThreads(1)
    imgs = synth.load_images("val")
    rng = np.random.default_rng(args.seed)
    rgbs, cx, cy, th, L, crop = [], [], [], [], [], []
    for l in LENGTHS:
        for _ in range((args.per_length + 3) // 4):
            rgb, centres = render.render_crop(rng, imgs, soft_prob=0.25, L=l, kind="uniform")
            for (x, y, _, t) in centres:
                cx.append(x)
                cy.append(y)
                # Still crops have no direction: any one.
                th.append(t if l > 0 else rng.uniform(-np.pi, np.pi))
                L.append(l)
                crop.append(len(rgbs))
            rgbs.append(rgb)
    f32 = lambda v: np.asarray(v, np.float32)  # noqa: E731
    h5_writer.write_h5(args.out, {"seed": args.seed, "photos": "bsds500-test", "crop_side": render.CROP},
                       {"rgb": np.stack(rgbs), "cx": f32(cx), "cy": f32(cy), "theta": f32(th), "length": f32(L),
                        "crop": f32(crop)})


if __name__ == "__main__":
    main()
