"""Training and evaluation samples for the blur-length model.

Physics as in ../blurnet/synth.py (whose Source, finish and sRGB curves this
reuses): a sharp photo in LINEAR light is moved during the exposure by a
motion field D(q) (px travelled during the whole exposure), the exposure
t in [-1/2, 1/2] is integrated with the midpoint rule at n = max(6, ceil(1.5 max|D|) + 1)
sub-frames (steps of at most 2/3 px), then exposure gain, Poisson-Gaussian noise,
sRGB, 8 bits and, with some probability, JPEG or an H.264-like block DCT.

Sub-pixel shifts use Lanczos-4 interpolation, not bilinear: bilinear
interpolation at a fractional shift is itself a blur (variance f(1-f) px^2,
1/6 on average), so a bilinear renderer's 'L px' reads longer than a true
box of L at short lengths (measured on a point: 2.42 px for L = 2, 1.66 for
L = 1), and a model trained on it reads real blur short.

Length convention (the one the C++ synth and the docs use): a point moving at
constant velocity during the exposure is spread uniformly over a segment of
length L = |D|, i.e. the PSF is a box of support L px. check_convention()
compares this renderer with an independent one (4x supersampled box filter).

Motion kinds: uniform translation; affine (translation + rotation/zoom, so
length and direction vary inside a patch); a foreground layer with its own
motion over the background (motion boundaries). The label of a sample is the
|D| of the layer visible at its centre, and the patch is resampled along
that layer's local direction plus a small jitter (the flow's direction is
never exact).
"""
import os
import sys

import cv2
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.append(os.path.join(HERE, "..", "blurnet"))  # after ours: both folders have a model.py
import synth  # noqa: E402  (Source, finish, load_images, srgb curves)
import patches as PT  # noqa: E402

CROP = 112                       # rendered crop side, px
L_RENDER_MAX = PT.L_MAX + 1.0    # a little past the last bin: the net learns to saturate
JITTER_DEG = 1.5
# Sub-frames per px of the longest travel: steps of at most 2/3 px, which the
# band-limited (Lanczos) shifts make enough (check_convention.py measures the
# agreement with a 4x supersampled box of 0.25 px steps).
SUBFRAMES_PER_PX = 1.5
MIN_SUBFRAMES = 6
INTERP = cv2.INTER_LANCZOS4
CENTRE_OFFSETS = [(-12, -12), (12, -12), (-12, 12), (12, 12), (0, -20), (0, 20)]  # samples per crop


def sample_length(rng):
    """8% sharp negatives, extra mass below 3 px, uniform up to L_RENDER_MAX."""
    return synth.sample_blur_length(rng, 0.08, L_RENDER_MAX)


def _field(rng, P, L, th, kind):
    yy, xx = np.mgrid[0:P, 0:P].astype(np.float32)
    D0 = np.array([L * np.cos(th), L * np.sin(th)], np.float32)
    if kind == "uniform":
        return np.stack([np.full((P, P), D0[0], np.float32), np.full((P, P), D0[1], np.float32)])
    # affine about the crop centre: D(q) = D0 + [[a,-b],[b,a]] (q - c); |a|,|b| <= 0.06
    # means up to ~2 px change of D across the 64-px window.
    a, b = rng.uniform(-0.06, 0.06, size=2)
    X, Y = xx - P / 2, yy - P / 2
    D = np.stack([D0[0] + a * X - b * Y, D0[1] + b * X + a * Y]).astype(np.float32)
    mag = np.sqrt((D ** 2).sum(0)).max()
    if mag > L_RENDER_MAX + 2:
        D *= (L_RENDER_MAX + 2) / mag
    return D


def subframes(L):
    """Midpoint-rule sub-frames for a travel of L px: 1.5 per px, and at
    least MIN_SUBFRAMES so that a short blur is a box, not 2-3 copies."""
    return max(MIN_SUBFRAMES, int(np.ceil(SUBFRAMES_PER_PX * L)) + 1) if L > 0 else 1


def _max_len(D):
    return float(np.sqrt((D ** 2).sum(0)).max())


def render_crop(rng, imgs, soft_prob=0.25, L=None, th=None, kind=None, noise=True, compress=True):
    """One rendered crop: rgb uint8 (P,P,3), and per sample centre (x, y,
    true length, true direction)."""
    P = CROP
    if L is None:
        L = sample_length(rng)
    if th is None:
        th = rng.uniform(0, 2 * np.pi)
    if kind is None:
        r = rng.random()
        kind = "uniform" if r < 0.55 else ("affine" if r < 0.8 else "object")
    bg = synth.Source(rng, imgs, P, soft_prob)
    yy, xx = np.mgrid[0:P, 0:P].astype(np.float32)
    D = _field(rng, P, L, th, "affine" if kind == "affine" else "uniform")
    fg = kind == "object"
    if fg:
        Df = _field(rng, P, sample_length(rng), rng.uniform(0, 2 * np.pi), "uniform")
        fsrc = synth.Source(rng, imgs, P, soft_prob)
        mask = synth._random_mask(rng, P)
        maxd = max(_max_len(D), _max_len(Df))
    else:
        maxd = _max_len(D)
    n = subframes(maxd)
    ts = (np.arange(n, dtype=np.float32) + 0.5) / n - 0.5
    acc = np.zeros((P, P, 3), np.float32)
    uniform_bg = kind != "affine"
    for t in ts:
        if uniform_bg:  # a translation: warpAffine needs no coordinate maps
            b = bg.shift(t * D[0, 0, 0], t * D[1, 0, 0], INTERP)
        else:
            b = bg.warp(xx - t * D[0], yy - t * D[1], interp=INTERP)
        if fg:
            mx, my = xx - t * Df[0], yy - t * Df[1]
            al = cv2.remap(mask, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)[:, :, None]
            b = al * fsrc.warp(mx, my, interp=INTERP) + (1 - al) * b
        acc += b
    rgb = synth.finish(acc / n, rng, noise, compress)
    out = []
    for dx, dy in CENTRE_OFFSETS:
        cx, cy = P / 2 + dx, P / 2 + dy
        iy, ix = int(round(cy)), int(round(cx))
        Dc = Df[:, iy, ix] if (fg and mask[iy, ix] > 0.5) else D[:, iy, ix]
        out.append((cx, cy, float(np.hypot(Dc[0], Dc[1])), float(np.arctan2(Dc[1], Dc[0]))))
    return rgb, out


def samples_from_crop(rng, rgb, centres, jitter_deg=JITTER_DEG, across=PT.ACROSS):
    """Resampled, normalised patches (n,across,64), lengths (n,), contrasts (n,)."""
    g = PT.grey(rgb)
    cx = np.array([c[0] for c in centres])
    cy = np.array([c[1] for c in centres])
    L = np.array([c[2] for c in centres], np.float32)
    th = np.array([c[3] for c in centres])
    still = L < 0.25
    th = np.where(still, rng.uniform(0, 2 * np.pi, len(th)), th)
    if jitter_deg > 0:
        j = np.clip(rng.normal(0, jitter_deg, len(th)), -3 * jitter_deg, 3 * jitter_deg)
        j *= rng.random(len(th)) < 0.8
        th = th + np.deg2rad(j)
    # A blur has no sign: half the samples look along -direction.
    th = th + np.pi * (rng.random(len(th)) < 0.5)
    p, contrast = PT.normalise(PT.resample(g, cx, cy, th, across))
    return p, L, contrast


def render_samples(seed, n, imgs, soft_prob=0.25, across=PT.ACROSS, **kw):
    """n samples from generator seeded with `seed`: (n,across,64) float16
    (normalised patches), lengths (n,), contrasts (n,)."""
    rng = np.random.default_rng(seed)
    ps, Ls, cs = [], [], []
    got = 0
    while got < n:
        rgb, centres = render_crop(rng, imgs, soft_prob, **kw)
        p, L, c = samples_from_crop(rng, rgb, centres, across=across)
        ps.append(p)
        Ls.append(L)
        cs.append(c)
        got += len(L)
    return (np.concatenate(ps)[:n].astype(np.float16), np.concatenate(Ls)[:n], np.concatenate(cs)[:n])


def box_blur_exact(hr, Ls):
    """Horizontal box of support Ls px on an image, with fractional end
    weights, by integer shifts only (no interpolation): the independent
    renderer of check_convention.py works at 4x resolution with it."""
    half = Ls / 2.0
    r = int(np.ceil(half)) + 1
    acc = np.zeros_like(hr, dtype=np.float64)
    total = 0.0
    for i in range(-r, r + 1):
        w = max(0.0, min(i + 0.5, half) - max(i - 0.5, -half))
        if w > 0:
            acc += w * np.roll(hr, i, axis=1)
            total += w
    return (acc / total).astype(np.float32)


def area_down(img, f):
    h, w = img.shape[0] // f * f, img.shape[1] // f * f
    return img[:h, :w].reshape(h // f, f, w // f, f, -1).mean(axis=(1, 3)).astype(np.float32)


if __name__ == "__main__":
    import time
    imgs = synth.load_images("train", limit=50)
    t = time.time()
    p, L, c = render_samples(1, 400, imgs)
    dt = time.time() - t
    print("%.2f ms/sample" % (dt / 400 * 1000), p.shape, L[:8], c[:8])
