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


def render_crop(rng, imgs, soft_prob=0.25, L=None, th=None, kind=None, noise=True, compress=True, x264_frame=None):
    """One rendered crop: rgb uint8 (P,P,3), and per sample centre (x, y,
    true length, true direction). With x264_frame = k the crop is instead an
    X264Clip whose k-th frame it is (its frames before encoding; encode_x264
    turns a batch of them into decoded crops)."""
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
    x264 = x264_frame is not None
    if x264:
        clip = X264Clip(rng, acc / n, L, th, x264_frame, noise)
    else:
        rgb = synth.finish(acc / n, rng, noise, compress)
    out = []
    for dx, dy in CENTRE_OFFSETS:
        cx, cy = P / 2 + dx, P / 2 + dy
        iy, ix = int(round(cy)), int(round(cx))
        Dc = Df[:, iy, ix] if (fg and mask[iy, ix] > 0.5) else D[:, iy, ix]
        out.append((cx, cy, float(np.hypot(Dc[0], Dc[1])), float(np.arctan2(Dc[1], Dc[0]))))
    if x264:
        clip.centres = out
        return clip, out
    return rgb, out


class X264Clip:
    """A crop as the k-th frame of a 6-frame clip in which the scene moves by
    f px per frame: frame j is the blurred crop moved by (j - k) f (Lanczos,
    reflected at the crop's edges, where new content enters), each frame
    with its own sensor noise. Encoded by H.264 (encode_x264), the k-th
    decoded frame carries what a real P or B frame does: motion-compensated
    prediction from earlier frames through the codec's sub-pel filters,
    which softens texture ALONG the motion, the direction the model reads.
    The motion f is along the blur (|f| >= L: alpha <= 1); a motionless
    crop (L = 0, a short shutter) gets a random direction, and its samples
    are read along it, as the estimator reads them along the flow."""
    FRAMES = 6

    def __init__(self, rng, lin, L, th, k, noise=True):
        self.k = k
        lo = max(L, 2.0)
        mag = min(40.0, rng.uniform(lo, lo + 26.0))
        self.th = th if L >= 0.25 else rng.uniform(0, 2 * np.pi)
        fx, fy = mag * np.cos(self.th), mag * np.sin(self.th)
        params = synth.sensor_params(rng) if noise else None
        P = lin.shape[0]
        self.frames = []
        for j in range(self.FRAMES):
            s = j - self.k
            M = np.array([[1, 0, s * fx], [0, 1, s * fy]], np.float64)
            f = lin if s == 0 else cv2.warpAffine(lin, M, (P, P), flags=INTERP, borderMode=cv2.BORDER_REFLECT101)
            self.frames.append(synth.expose(f, rng, params))


def encode_x264(clips, path, cols=8, bits_per_px=None):
    """Decoded k-th frames (uint8 RGB crops) of X264Clips, encoded together
    as one mosaic video at `path` (the caller's to remove); the clips of one
    call share their frame index k.
    bits_per_px None: OpenCV's FFmpeg writer (libx264, the product's own
    `synth --format mp4` path and its default rate control); a number: the
    ffmpeg tool's libx264 at that average rate (bits per pixel per frame;
    the BSD-like MP4 clips average about 0.24, a GoPro at 45 Mbit/s 1080p30
    about 0.7)."""
    P = clips[0].frames[0].shape[0]
    rows = (len(clips) + cols - 1) // cols
    W, H = cols * P, rows * P
    mosaics = []
    for j in range(X264Clip.FRAMES):
        mosaic = np.zeros((H, W, 3), np.uint8)
        for i, c in enumerate(clips):
            r, q = divmod(i, cols)
            mosaic[r * P:(r + 1) * P, q * P:(q + 1) * P] = c.frames[j]
        mosaics.append(mosaic)
    if bits_per_px is None:
        w = cv2.VideoWriter(path, cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*"avc1"), 15, (W, H))
        if not w.isOpened():
            raise RuntimeError("encode_x264: no H.264 writer in this OpenCV")
        for m in mosaics:
            w.write(np.ascontiguousarray(m[:, :, ::-1]))
        w.release()
    else:
        import subprocess
        rate = int(bits_per_px * W * H * 15)
        subprocess.run(["ffmpeg", "-v", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", "%dx%d" % (W, H),
                        "-r", "15", "-i", "-", "-c:v", "libx264", "-b:v", str(rate), "-pix_fmt", "yuv420p", path],
                       input=b"".join(m.tobytes() for m in mosaics), check=True)
    cap = cv2.VideoCapture(path, cv2.CAP_FFMPEG)
    k = clips[0].k
    assert all(c.k == k for c in clips)
    frame = None
    for j in range(k + 1):
        ok, frame = cap.read()
        if not ok:
            raise RuntimeError("encode_x264: decoding stopped at frame %d of %s" % (j, path))
    cap.release()
    out = []
    for i in range(len(clips)):
        r, q = divmod(i, cols)
        out.append(np.ascontiguousarray(frame[r * P:(r + 1) * P, q * P:(q + 1) * P, ::-1]))
    return out


def samples_from_crop(rng, rgb, centres, jitter_deg=JITTER_DEG, across=PT.ACROSS, still_dir=None):
    """Resampled, normalised patches (n,across,64), lengths (n,), contrasts (n,).
    Motionless samples are read along still_dir (rad) if given (the clip's
    motion, which the codec followed), else along a random direction."""
    g = PT.grey(rgb)
    cx = np.array([c[0] for c in centres])
    cy = np.array([c[1] for c in centres])
    L = np.array([c[2] for c in centres], np.float32)
    th = np.array([c[3] for c in centres])
    still = L < 0.25
    th = np.where(still, rng.uniform(0, 2 * np.pi, len(th)) if still_dir is None else still_dir, th)
    if jitter_deg > 0:
        j = np.clip(rng.normal(0, jitter_deg, len(th)), -3 * jitter_deg, 3 * jitter_deg)
        j *= rng.random(len(th)) < 0.8
        th = th + np.deg2rad(j)
    # A blur has no sign: half the samples look along -direction.
    th = th + np.pi * (rng.random(len(th)) < 0.5)
    p, contrast = PT.normalise(PT.resample(g, cx, cy, th, across))
    return p, L, contrast


def render_samples(seed, n, imgs, soft_prob=0.25, across=PT.ACROSS, x264_prob=0.0, x264_batch=64, x264_bpp=None,
                   **kw):
    """n samples from generator seeded with `seed`: (n,across,64) float16
    (normalised patches), lengths (n,), contrasts (n,). A share x264_prob of
    the crops goes through real H.264 (X264Clip), x264_batch crops per
    encoded mosaic, at OpenCV's default rate (x264_bpp None) or at a rate
    drawn log-uniformly from the range x264_bpp = (lo, hi) bits per pixel
    per frame."""
    rng = np.random.default_rng(seed)
    ps, Ls, cs = [], [], []
    pending = []
    got = 0

    def add(rgb, centres, still_dir=None):
        p, L, c = samples_from_crop(rng, rgb, centres, across=across, still_dir=still_dir)
        ps.append(p)
        Ls.append(L)
        cs.append(c)
        return len(L)

    def flush():
        import tempfile
        fd, path = tempfile.mkstemp(suffix=".mp4")
        os.close(fd)
        bpp = None if x264_bpp is None else float(np.exp(rng.uniform(np.log(x264_bpp[0]), np.log(x264_bpp[1]))))
        try:
            decoded = encode_x264(pending, path, bits_per_px=bpp)
        finally:
            if os.path.exists(path):  # a failed encode or decode leaves it behind
                os.remove(path)
        for clip, rgb in zip(pending, decoded):
            add(rgb, clip.centres, clip.th)
        pending.clear()

    k = int(rng.integers(0, X264Clip.FRAMES - 1)) if x264_prob > 0 else 0  # the estimator reads F_0 .. F_{n-2}
    while got < n:
        x264 = x264_prob > 0 and rng.random() < x264_prob
        crop, centres = render_crop(rng, imgs, soft_prob, x264_frame=k if x264 else None, **kw)
        if x264:
            pending.append(crop)
            got += len(centres)
            if len(pending) == x264_batch:
                flush()
                k = int(rng.integers(0, X264Clip.FRAMES - 1))
        else:
            got += add(crop, centres)
    if pending:
        flush()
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
