"""Where the blur-length model's errors come from, measured on held-out or
training photos with the training renderer (render.py) and the PyTorch twin
of a weight file (the C++ engine matches it layer by layer).

  /usr/bin/python3 weights-tools/blurlength/diagnose.py conditions [--weights W] [--n N]
      False blur and length error per rendering condition (bsds500-test):
      clean (no noise, no codec, no soft source), + sensor noise, + codec,
      and the training mix (25% soft sources). Answers: is the false blur
      the noise, the codec, the soft sources, or the model itself?
      --flips: the same with the four exact flips of each patch averaged.
  /usr/bin/python3 weights-tools/blurlength/diagnose.py curve [--weights W] [--n N] [--split train|val]
      The reading against the true length: quartiles of the measured
      samples, and the mean of those above the method's 1 px cutoff (what a
      patch mean averages). The curve a length calibration would invert.

"Measured" is the product's rule (contrast >= 0.02, spread <= 1.5 px);
uniform blur along an exact direction, as the accuracy gate renders it.
"""
import argparse
import os
import sys

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(HERE, ".."))
import model as M  # noqa: E402
import render  # noqa: E402
import synth  # noqa: E402
from make_fixtures import load_net  # noqa: E402

MIN_CONTRAST, MAX_SPREAD = 0.02, 1.5  # the C++ FlowGuidedParams defaults


def measured(contrast, spread):
    return (contrast >= MIN_CONTRAST) & (spread <= MAX_SPREAD)


def decode_flipped(net, x):
    """Expectation and spread of the length distribution averaged over the
    four exact symmetries of a patch (flips along and across)."""
    p = 0
    for axes in ([], [2], [3], [2, 3]):
        xf = torch.flip(x, axes) if axes else x
        p = p + torch.softmax(net(xf).float(), 1) / 4
    return M.decode_probs(p)[:2]


def readings(net, imgs, rng, L, n, flips=False, **kw):
    """Decoded length, spread, contrast of n samples at true length L."""
    xs, cs = [], []
    while sum(len(a) for a in xs) < n:
        rgb, centres = render.render_crop(rng, imgs, L=L, kind="uniform", **kw)
        p, _, c = render.samples_from_crop(rng, rgb, centres, jitter_deg=0, across=net.across)
        xs.append(p)
        cs.append(c)
    x = torch.from_numpy(np.concatenate(xs)[:n].astype(np.float32))[:, None]
    with torch.no_grad():
        e, sd = decode_flipped(net, x) if flips else M.decode(net(x))[:2]
    return e.numpy(), sd.numpy(), np.concatenate(cs)[:n]


def conditions(net, n, flips):
    imgs = synth.load_images("val")
    print("| condition | still: measured | still: > 1 px | still: median (px) | median signed error at L = 1 / 2 / 3 / 4 px |")
    print("| --- | --- | --- | --- | --- |")
    for name, soft, noise, codec in [("clean", 0, False, False), ("sensor noise", 0, True, False),
                                     ("noise + codec", 0, True, True), ("training mix (25% soft)", 0.25, True, True)]:
        rng = np.random.default_rng(5)
        e, sd, c = readings(net, imgs, rng, 0.0, n, flips, soft_prob=soft, noise=noise, compress=codec)
        m = measured(c, sd)
        signed = []
        for L in (1.0, 2.0, 3.0, 4.0):
            el, sdl, cl = readings(net, imgs, rng, L, n, flips, soft_prob=soft, noise=noise, compress=codec)
            ml = measured(cl, sdl)
            signed.append("%+.2f" % np.median(el[ml] - L))
        print("| %s | %.0f%% | %.1f%% | %.2f | %s |" % (name, 100 * m.mean(), 100 * (e[m] > 1).mean(), np.median(e[m]),
                                                       " / ".join(signed)), flush=True)


def curve(net, n, split):
    imgs = synth.load_images(split)
    rng = np.random.default_rng(99)
    print("| true L (px) | measured | reading: quartiles (px) | share > 1 px | mean of readings > 1 px |")
    print("| --- | --- | --- | --- | --- |")
    for L in [0, 0.5, 1, 1.5, 2, 2.5, 3, 3.5, 4, 5, 6, 8, 10, 12, 16]:
        e, sd, c = readings(net, imgs, rng, float(L), n, soft_prob=0.25)
        m = measured(c, sd)
        v = e[m]
        q = np.percentile(v, [25, 50, 75])
        print("| %g | %.0f%% | %.2f / %.2f / %.2f | %.0f%% | %.2f |" % (L, 100 * m.mean(), *q, 100 * (v > 1).mean(),
                                                                      v[v > 1].mean()), flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", choices=["conditions", "curve"])
    ap.add_argument("--weights", default=os.path.join(HERE, "..", "..", "weights", "blurlength.h5"))
    ap.add_argument("--n", type=int, default=480, help="samples per row")
    ap.add_argument("--flips", action="store_true", help="`conditions`: average the four flips of each patch")
    ap.add_argument("--split", default="train", choices=["train", "val"], help="photos for `curve`")
    a = ap.parse_args()
    import cv2
    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    net = load_net(a.weights)
    if a.what == "conditions":
        conditions(net, a.n, a.flips)
    else:
        curve(net, a.n, a.split)


if __name__ == "__main__":
    main()
