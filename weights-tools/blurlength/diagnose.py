"""Where the blur-length model's errors come from, measured on held-out or
training photos with the training renderer (render.py) and the PyTorch twin
of a weight file (the C++ engine matches it layer by layer).

  /usr/bin/python3 weights-tools/blurlength/diagnose.py conditions [--weights W] [--n N]
      False blur and length error per rendering condition (bsds500-test):
      clean (no noise, no codec, no soft source), + sensor noise, + codec,
      and the training mix (25% soft sources). Answers: is the false blur
      the noise, the codec, the soft sources, or the model itself?
      --flips: the same with the four exact flips of each patch averaged;
      --long: the signed error at 8, 12 and 16 px instead of 1-4 px.
  /usr/bin/python3 weights-tools/blurlength/diagnose.py curve [--weights W] [--n N] [--split train|val]
      The reading against the true length: quartiles of the measured
      samples, and the mean of those above the method's 1 px cutoff (what a
      patch mean averages). The curve a length calibration would invert.

  /usr/bin/python3 weights-tools/blurlength/diagnose.py rules [--weights W] [--n N]
      Could a stricter "measured" rule meet the false-blur target? The
      held-out set of the accuracy gate (make_eval_set.py's lengths and
      renderer, bsds500-test), each sample read along its direction and
      turned 90 degrees, scored under spread limits and anisotropy gates.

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


def conditions(net, n, flips, lengths=(1.0, 2.0, 3.0, 4.0)):
    imgs = synth.load_images("val")
    print("| condition | still: measured | still: > 1 px | still: median (px) | median signed error at L = %s px |"
          % " / ".join("%g" % L for L in lengths))
    print("| --- | --- | --- | --- | --- |")
    for name, soft, noise, codec in [("clean", 0, False, False), ("sensor noise", 0, True, False),
                                     ("noise + codec", 0, True, True), ("training mix (25% soft)", 0.25, True, True)]:
        rng = np.random.default_rng(5)
        e, sd, c = readings(net, imgs, rng, 0.0, n, flips, soft_prob=soft, noise=noise, compress=codec)
        m = measured(c, sd)
        signed = []
        for L in lengths:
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


def rules(net, n):
    from make_eval_set import LENGTHS
    imgs = synth.load_images("val")
    rng = np.random.default_rng(777)
    along, across, spread, contrast, length = [], [], [], [], []
    for L in LENGTHS:
        got = 0
        while got < n:
            rgb, centres = render.render_crop(rng, imgs, soft_prob=0.25, L=L, kind="uniform")
            g = render.PT.grey(rgb)
            cx, cy = np.array([c[0] for c in centres]), np.array([c[1] for c in centres])
            th = np.array([c[3] for c in centres]) if L > 0 else rng.uniform(-np.pi, np.pi, len(centres))
            reads = []
            for t in (th, th + np.pi / 2):
                x, c = render.PT.normalise(render.PT.resample(g, cx, cy, t, net.across))
                with torch.no_grad():
                    e, sd = M.decode(net(torch.from_numpy(x)[:, None]))[:2]
                reads.append((e.numpy(), sd.numpy(), c))
            along.append(reads[0][0]), across.append(reads[1][0]), spread.append(reads[0][1])
            contrast.append(reads[0][2]), length.append(np.full(len(centres), L, np.float32))
            got += len(centres)
    e, ex, sd, c, Ls = (np.concatenate(v) for v in (along, across, spread, contrast, length))
    texture = c >= MIN_CONTRAST
    print("| rule | still: measured, > 1 px | " + " | ".join("L = %g: measured, median abs / signed" % L for L in LENGTHS[1:]) + " |")
    print("| --- " * len(LENGTHS) + "| --- |")
    def row(name, keep, reading=e):
        cells = []
        for L in LENGTHS:
            m = (Ls == L) & keep
            v = reading[m] - L
            share = 100 * m.sum() / max(1, (Ls == L).sum())
            if L == 0:
                cells.append("%.0f%%, %.1f%%" % (share, 100 * (v > 1).mean() if m.any() else 0))
            else:
                cells.append("%.0f%%, %.2f / %+.2f" % (share, np.median(abs(v)), np.median(v)) if m.any() else "-")
        print("| %s | %s |" % (name, " | ".join(cells)), flush=True)
    for s_max in (1.5, 1.0, 0.8, 0.6):
        row("spread <= %.1f px%s" % (s_max, " (the product's)" if s_max == 1.5 else ""), texture & (sd <= s_max))
    row("spread <= max(0.6, 0.15 L) px", texture & (sd <= np.minimum(1.5, np.maximum(0.6, 0.15 * e))))
    for t in (0.0, 0.3, 0.5):
        row("product + along - across >= %.1f px" % t, texture & (sd <= MAX_SPREAD) & (e - ex >= t))
    row("product, 0 px where along - across < 0.5 px", texture & (sd <= MAX_SPREAD), np.where(e - ex >= 0.5, e, 0.0))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", choices=["conditions", "curve", "rules"])
    ap.add_argument("--weights", default=os.path.join(HERE, "..", "..", "weights", "blurlength.h5"))
    ap.add_argument("--n", type=int, default=480, help="samples per row")
    ap.add_argument("--flips", action="store_true", help="`conditions`: average the four flips of each patch")
    ap.add_argument("--long", action="store_true", help="`conditions`: the signed error at 8, 12 and 16 px instead")
    ap.add_argument("--split", default="train", choices=["train", "val"], help="photos for `curve`")
    a = ap.parse_args()
    import cv2
    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    net = load_net(a.weights)
    if a.what == "conditions":
        conditions(net, a.n, a.flips, (8.0, 12.0, 16.0) if a.long else (1.0, 2.0, 3.0, 4.0))
    elif a.what == "rules":
        rules(net, a.n)
    else:
        curve(net, a.n, a.split)


if __name__ == "__main__":
    main()
