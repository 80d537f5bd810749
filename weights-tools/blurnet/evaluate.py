#!/usr/bin/env python3
"""evaluate.py CKPT.pt|WEIGHTS.h5 [--images N] [--patch P] [--json OUT]

Accuracy of the blur classifier on UNIFORM linear blur rendered by synth.py
from held-out photos (bsds500-test): lengths d in {1, 2, 4, 8, 12, 16} px,
directions 0, 22.5, ..., 157.5 deg, with sensor noise and 8-bit
quantisation but no compression. For each d and each decoder: the median
and mean absolute error of the decoded |K| (px), its median signed error
(positive: too long; it tells a bias from scatter) and the median and mean
direction error (deg, modulo 180), over all pixels at least 16 px inside
each patch. Prints a markdown table (the training card's) and writes JSON.

Loads a train.py checkpoint, or an HDF5 weight file (the Caffe form the
C++ net reads, via load_state_dict_caffe).
"""
import argparse
import json
import os
import sys

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import labels  # noqa: E402
import model as M  # noqa: E402
import synth  # noqa: E402

DISPS = [1, 2, 4, 8, 12, 16]
ANGLES = [i * 22.5 for i in range(8)]


def load(path):
    if path.endswith(".h5"):
        net, u, v, _ = M.load_h5(path)
        return net, u, v, {"source": path}
    ck = torch.load(path, map_location="cpu")
    c = ck["config"]
    net = M.BlurNet(c["widths"], len(c["u_classes"]), len(c["v_classes"]))
    net.load_state_dict(ck["model"])
    return net, np.array(c["u_classes"], np.float32), np.array(c["v_classes"], np.float32), \
        {"source": path, "step": ck.get("step")}


def evaluate(net, u, v, imgs, n_images, P, seed=7):
    net.eval()
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(imgs), size=min(n_images, len(imgs)), replace=False)
    m = 16
    res = {}
    for d in DISPS:
        acc = {mode: {"mag": [], "ang": []} for mode in ["argmax", "subpixel"]}
        for a in ANGLES:
            xs = []
            for i in pick:
                rgb, _ = synth.render(rng, [imgs[i]], P, disp=float(d), angle=np.deg2rad(a), compress=False)
                xs.append(rgb)
            with torch.no_grad():
                lg = net(M.rgb_to_input(np.stack(xs)))
            K = torch.tensor([d * np.cos(np.deg2rad(a)), d * np.sin(np.deg2rad(a))], dtype=torch.float32)
            K = K.view(1, 2, 1, 1).expand(len(xs), 2, P, P)
            for mode in acc:
                Kh, _ = labels.decode(lg, u, v, mode)
                _, mag, ang = labels.errors(Kh, K)
                acc[mode]["mag"].append(mag[:, m:-m, m:-m].flatten())
                acc[mode]["ang"].append(ang[:, m:-m, m:-m].flatten())
        for mode in acc:
            mg, an = torch.cat(acc[mode]["mag"]), torch.cat(acc[mode]["ang"])
            res.setdefault(mode, {})[d] = {"mag_median": float(mg.abs().median()), "mag_mean": float(mg.abs().mean()),
                                           "mag_signed_median": float(mg.median()),
                                           "ang_median": float(an.median()), "ang_mean": float(an.mean())}
    return res


STILL_SCALES = [1.0, synth.BSD_LIKE_UPSCALE]
BORDER = 16  # px: pixels this close to a patch edge are not scored


@torch.no_grad()
def still_blur_lengths(net, rgb, u, v, device="cpu", bs=8):
    """|K| (px, subpixel decoder) the net reports on motionless patches
    rgb (n,P,P,3), over the pixels BORDER px inside, flattened. Every one
    above 1 px is a false blur (train.py logs its share at each validation)."""
    was_training = net.training
    net.eval()
    out = []
    for i in range(0, len(rgb), bs):
        Kh, _ = labels.decode(net(M.rgb_to_input(rgb[i:i + bs]).to(device)), u, v, "subpixel")
        out.append(Kh.norm(dim=1)[:, BORDER:-BORDER, BORDER:-BORDER].flatten().cpu())
    net.train(was_training)
    return torch.cat(out)


def false_blur(net, u, v, imgs, n_patches, P, seed=8):
    """Share of pixels reported blurred by more than 1 px on motionless
    held-out patches, at native scale and upscaled 1.64x (the BSD-like
    benchmark's 481x321 -> 640x480 photos)."""
    out = {}
    for scale in STILL_SCALES:
        m = still_blur_lengths(net, synth.render_stills_upscaled(imgs, n_patches, P, scale, seed), u, v,
                               bs=n_patches)
        out[str(scale)] = {"frac_gt_1px": float((m > 1).float().mean()), "median_px": float(m.median())}
    return out


def table(res):
    lines = ["| d (px) | decoder | median abs err \\|K\\| (px) | mean abs err \\|K\\| (px) | median signed err (px) "
             "| median dir err (deg) | mean dir err (deg) |",
             "|---|---|---|---|---|---|---|"]
    for d in DISPS:
        for mode in ["argmax", "subpixel"]:
            r = res[mode][d]
            lines.append("| %d | %s | %.2f | %.2f | %+.2f | %.1f | %.1f |" % (
                d, mode, r["mag_median"], r["mag_mean"], r["mag_signed_median"], r["ang_median"], r["ang_mean"]))
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("weights")
    ap.add_argument("--images", type=int, default=24)
    ap.add_argument("--patch", type=int, default=128)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    net, u, v, meta = load(a.weights)
    imgs = synth.load_images("val")
    res = evaluate(net, u, v, imgs, a.images, a.patch)
    print(table(res))
    still = false_blur(net, u, v, imgs, 3 * a.images, a.patch)
    print("\nMotionless patches (%d, subpixel decoder): false blur > 1 px" % (3 * a.images))
    for scale, r in still.items():
        print("  photo scale %sx: %.1f%% of pixels, median |K| %.2f px" % (scale, 100 * r["frac_gt_1px"], r["median_px"]))
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"meta": meta, "images": a.images, "patch": a.patch, "results": res,
                       "false_blur_still": still}, f, indent=1)


if __name__ == "__main__":
    main()
