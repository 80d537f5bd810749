"""Physically rendered motion-blur training data for the blur classifier.

A blurred pixel is the time average, over the exposure, of the sharp scene
moving past it. We render exactly that: the exposure t in [-1/2, 1/2] is
sampled densely (about 1.5 samples per pixel of travel), each sample is a
bilinear warp (cv2.remap) of the sharp photo by t * D(q), and the samples are
averaged in LINEAR light (inverse sRGB first, sRGB again at the end). No
rasterised kernel is ever convolved, so sub-pixel displacements and spatially
varying fields are rendered as faithfully as the bilinear interpolant allows.

Motion fields D(q) (px travelled during the exposure):
  * uniform translation (camera shake along a line),
  * affine = translation + in-plane rotation + zoom about a random centre
    (spatially varying length and direction),
  * an optional foreground layer (a second photo's texture inside a random
    soft-edged ellipse/polygon) with its own motion, composited over the
    background at every time sample, so occlusion boundaries are rendered too.
Ground truth K(q) = D of the layer visible at q at mid-exposure, with the
modulo-pi convention kx >= 0 (both components flipped when kx < 0).

After the optics: random exposure gain, Poisson-Gaussian sensor noise
(variance a*x + b in linear light), sRGB, 8-bit quantisation, then with some
probability JPEG (cv2.imencode, random quality) or an H.264-like artefact
(8x8 block DCT with a flat quantiser on luma and 2x-subsampled chroma).
"""
import glob
import os

import cv2
import numpy as np

SHARED = os.environ.get("SHUTTERSCOPE_SHARED", os.path.join(os.path.dirname(__file__), "..", "..", "..", "shared"))
MAX_DISP = 25.0  # px, largest |K| rendered


def _debian_images():
    out = []
    try:
        import skimage
        d = os.path.join(os.path.dirname(skimage.__file__), "data")
        for n in ["astronaut.png", "coffee.png", "chelsea.png", "rocket.jpg", "motorcycle_left.png",
                  "motorcycle_right.png", "retina.jpg", "hubble_deep_field.jpg", "immunohistochemistry.png",
                  "ihc.png", "color.png", "brick.png", "grass.png", "gravel.png", "camera.png", "coins.png",
                  "moon.png", "page.png", "text.png"]:
            p = os.path.join(d, n)
            if os.path.exists(p):
                out.append(p)
    except ImportError:
        pass
    cv = "/usr/share/doc/opencv-doc/examples/data"
    for p in sorted(glob.glob(os.path.join(cv, "*.jpg")) + glob.glob(os.path.join(cv, "*.png"))):
        out.append(p)
    return out


def image_paths(split):
    """'train': bsds500-train + kodak24 + Debian sample photos; 'val': bsds500-test (held out)."""
    root = os.path.join(SHARED, "data", "images")
    if split == "train":
        ps = sorted(glob.glob(os.path.join(root, "bsds500-train", "*")) + glob.glob(os.path.join(root, "kodak24", "*")))
        ps += _debian_images()
    elif split == "val":
        ps = sorted(glob.glob(os.path.join(root, "bsds500-test", "*")))
    else:
        raise ValueError(split)
    return ps


def srgb_to_linear(x):
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4).astype(np.float32)


def linear_to_srgb(x):
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055).astype(np.float32)


def load_images(split, min_side=160, limit=0):
    """Linear-light float32 RGB images (H,W,3); tiny or unreadable files
    skipped; with limit > 0 the first `limit` usable ones (tests)."""
    imgs = []
    for p in image_paths(split):
        if limit and len(imgs) >= limit:
            break
        bgr = cv2.imread(p, cv2.IMREAD_COLOR)
        if bgr is None or min(bgr.shape[:2]) < min_side:
            continue
        rgb = bgr[:, :, ::-1].astype(np.float32) / 255.0
        imgs.append(srgb_to_linear(rgb))
    if not imgs:
        raise RuntimeError("no %s images found under %s" % (split, SHARED))
    return imgs


def sample_blur_length(rng, p_sharp, l_max):
    """Blur length: exactly 0 with probability p_sharp (sharp negatives),
    U(0, 3) px up to a cumulative 0.30 (extra mass where short blur is hard),
    else U(0, l_max)."""
    r = rng.random()
    if r < p_sharp:
        return 0.0
    if r < 0.30:
        return rng.uniform(0.0, 3.0)
    return rng.uniform(0.0, l_max)


def _sample_disp(rng):
    """The blur net's lengths: 6% sharp, uniform up to MAX_DISP."""
    return sample_blur_length(rng, 0.06, MAX_DISP)


def motion_field(rng, P, kind=None):
    """D (2,P,P) px over the exposure, float32; |D| <= MAX_DISP everywhere."""
    yy, xx = np.mgrid[0:P, 0:P].astype(np.float32)
    d = _sample_disp(rng)
    th = rng.uniform(0, 2 * np.pi)
    tx, ty = d * np.cos(th), d * np.sin(th)
    if kind is None:
        kind = "uniform" if rng.random() < 0.55 else "affine"
    if kind == "uniform":
        D = np.stack([np.full((P, P), tx, np.float32), np.full((P, P), ty, np.float32)])
    else:
        cx, cy = rng.uniform(-0.5 * P, 1.5 * P, size=2)
        phi = rng.uniform(-1, 1) * 30.0 / P        # rotation during the exposure, rad
        zoom = rng.uniform(-1, 1) * 30.0 / P       # relative scale change during the exposure
        a = (1 + zoom) * np.cos(phi) - 1
        b = (1 + zoom) * np.sin(phi)
        X, Y = xx - cx, yy - cy
        D = np.stack([tx + a * X - b * Y, ty + b * X + a * Y]).astype(np.float32)
    mag = np.sqrt((D ** 2).sum(0)).max()
    if mag > MAX_DISP:
        D *= MAX_DISP / mag
    return D


def _random_mask(rng, P):
    """Soft-edged (1-2 px) ellipse or polygon covering 10-60% of the patch, float32 (S,S)."""
    m = np.zeros((P, P), np.uint8)
    c = rng.uniform(0.2 * P, 0.8 * P, size=2)
    if rng.random() < 0.5:
        ax = rng.uniform(0.15 * P, 0.45 * P, size=2)
        cv2.ellipse(m, (int(c[0]), int(c[1])), (int(ax[0]), int(ax[1])), rng.uniform(0, 180), 0, 360, 255, -1)
    else:
        n = rng.integers(3, 8)
        ang = np.sort(rng.uniform(0, 2 * np.pi, n))
        rad = rng.uniform(0.15 * P, 0.45 * P, n)
        pts = np.stack([c[0] + rad * np.cos(ang), c[1] + rad * np.sin(ang)], 1).astype(np.int32)
        cv2.fillPoly(m, [pts], 255)
    m = cv2.GaussianBlur(m.astype(np.float32) / 255.0, (0, 0), rng.uniform(0.3, 1.0))
    return m


class Source:
    """A sharp photo placed under the patch: pixel q of the patch reads the
    (rescaled) photo at q + origin."""

    def __init__(self, rng, imgs, P, soft_prob=0.0):
        img = imgs[rng.integers(len(imgs))]
        # Downscaling by 0.5-1 removes residual camera blur from the photos.
        s = rng.uniform(0.5, 1.0)
        optical_sigma = 0.0
        # Real footage is rarely that sharp: upscaled frames and lens blur are
        # soft in every direction. Without such sources the net reads softness
        # as 1-3 px of linear blur (18% of the pixels of a sharp photo
        # upscaled 1.64x did, against 2% at native scale), which the estimator
        # then takes for exposure. The label stays the motion alone.
        # (No draw at soft_prob 0, so the validation set renders as before.)
        if soft_prob > 0 and rng.random() < soft_prob:
            if rng.random() < 0.6:
                s = rng.uniform(1.1, 2.2)
            else:
                optical_sigma = rng.uniform(0.4, 1.2)
        need = P + 2 * (MAX_DISP + 4)
        s = max(s, need / min(img.shape[:2]))
        if abs(s - 1) > 1e-3:
            img = cv2.resize(img, None, fx=s, fy=s, interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)
        if optical_sigma > 0:
            img = cv2.GaussianBlur(img, (0, 0), optical_sigma)
        if rng.random() < 0.5:
            img = img[:, ::-1]
        if rng.random() < 0.5:
            img = np.ascontiguousarray(img.transpose(1, 0, 2))
        self.img = np.ascontiguousarray(img)
        self.P = P
        h, w = img.shape[:2]
        m = MAX_DISP / 2 + 2
        self.ox = rng.uniform(m, max(m, w - P - m))
        self.oy = rng.uniform(m, max(m, h - P - m))

    def shift(self, tx, ty, interp=cv2.INTER_LINEAR):
        """warp() for a uniform translation (pixel q reads the photo at
        q - (tx, ty) + origin), without coordinate maps."""
        M = np.array([[1, 0, self.ox - tx], [0, 1, self.oy - ty]], np.float64)
        return cv2.warpAffine(self.img, M, (self.P, self.P), flags=interp | cv2.WARP_INVERSE_MAP,
                              borderMode=cv2.BORDER_REFLECT101)

    def warp(self, mx, my, img=None, interp=cv2.INTER_LINEAR):
        img = self.img if img is None else img
        return cv2.remap(img, mx + self.ox, my + self.oy, interp, borderMode=cv2.BORDER_REFLECT101)


def _h264_like(rgb_u8, rng):
    """8x8 block DCT with a flat quantiser on Y and 2x-subsampled chroma."""
    q = rng.uniform(4, 28)
    ycc = cv2.cvtColor(rgb_u8, cv2.COLOR_RGB2YCrCb).astype(np.float32)
    out = np.empty_like(ycc)
    for ch in range(3):
        plane = ycc[:, :, ch]
        h, w = plane.shape
        sub = ch > 0
        if sub:
            plane = cv2.resize(plane, (w // 2, h // 2), interpolation=cv2.INTER_AREA)
        ph, pw = plane.shape
        H8, W8 = (ph + 7) // 8 * 8, (pw + 7) // 8 * 8
        pad = cv2.copyMakeBorder(plane, 0, H8 - ph, 0, W8 - pw, cv2.BORDER_REPLICATE) - 128.0
        res = np.empty_like(pad)
        qq = q * (1.5 if sub else 1.0)
        for by in range(0, H8, 8):
            for bx in range(0, W8, 8):
                blk = cv2.dct(np.ascontiguousarray(pad[by:by + 8, bx:bx + 8]))
                res[by:by + 8, bx:bx + 8] = cv2.idct(np.round(blk / qq) * qq)
        plane = res[:ph, :pw] + 128.0
        if sub:
            plane = cv2.resize(plane, (w, h), interpolation=cv2.INTER_LINEAR)
        out[:, :, ch] = plane
    return cv2.cvtColor(np.clip(out, 0, 255).round().astype(np.uint8), cv2.COLOR_YCrCb2RGB)


def sensor_params(rng):
    """Exposure gain, shot-noise gain a and read-noise variance b of one
    capture (the same for every frame of a clip)."""
    return rng.uniform(0.6, 1.4), 10 ** rng.uniform(-4.5, -2.3), 10 ** rng.uniform(-7, -3.7)


def expose(lin, rng, params=None):
    """Linear RGB float -> gain and Poisson-Gaussian noise (params from
    sensor_params; None: noise-free) -> sRGB uint8."""
    if params is not None:
        gain, a, b = params
        lin = lin * gain
        lin = lin + rng.standard_normal(lin.shape).astype(np.float32) * np.sqrt(np.clip(lin, 0, 1) * a + b)
    return np.clip(linear_to_srgb(lin) * 255.0 + 0.5, 0, 255).astype(np.uint8)


def finish(lin, rng, noise=True, compress=True):
    """Linear RGB float -> sensor noise -> sRGB uint8 -> optional compression."""
    u8 = expose(lin, rng, sensor_params(rng) if noise else None)
    if compress:
        r = rng.random()
        if r < 0.35:
            ok, buf = cv2.imencode(".jpg", u8[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(35, 96))])
            u8 = cv2.imdecode(buf, cv2.IMREAD_COLOR)[:, :, ::-1]
        elif r < 0.50:
            u8 = _h264_like(u8, rng)
    return np.ascontiguousarray(u8)


def render_layer_samples(src, D, P, ts):
    yy, xx = np.mgrid[0:P, 0:P].astype(np.float32)
    for t in ts:
        yield src.warp(xx - t * D[0], yy - t * D[1])


def render(rng, imgs, P=128, fg_prob=0.45, uniform_only=False, disp=None, angle=None, noise=True,
           compress=True, soft_prob=0.0):
    """One training sample: rgb uint8 (P,P,3), K float32 (2,P,P) with kx >= 0.

    disp/angle (px, rad) force a uniform blur (evaluation); soft_prob is the
    share of sources made soft (upscaled or optically blurred, see Source)."""
    if disp is not None:
        D = np.stack([np.full((P, P), disp * np.cos(angle), np.float32),
                      np.full((P, P), disp * np.sin(angle), np.float32)])
        fg = False
    else:
        D = motion_field(rng, P, "uniform" if uniform_only else None)
        fg = (not uniform_only) and rng.random() < fg_prob
    bg = Source(rng, imgs, P, soft_prob)
    yy, xx = np.mgrid[0:P, 0:P].astype(np.float32)
    if fg:
        Df = motion_field(rng, P)
        fsrc = Source(rng, imgs, P, soft_prob)
        mask = _random_mask(rng, P)
        # The mask moves with the foreground: it is sampled in patch coordinates.
        fsrc_mask = mask[:, :, None]
        maxd = max(np.abs(D).max(), np.abs(Df).max())
    else:
        maxd = np.abs(D).max()
    n = int(np.ceil(1.5 * maxd)) + 1
    ts = (np.arange(n, dtype=np.float32) + 0.5) / n - 0.5 if n > 1 else np.zeros(1, np.float32)
    acc = np.zeros((P, P, 3), np.float32)
    for t in ts:
        b = bg.warp(xx - t * D[0], yy - t * D[1])
        if fg:
            mx, my = xx - t * Df[0], yy - t * Df[1]
            f = fsrc.warp(mx, my)
            al = cv2.remap(mask, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)[:, :, None]
            b = al * f + (1 - al) * b
        acc += b
    lin = acc / len(ts)
    K = D.copy()
    if fg:
        K = np.where(fsrc_mask[:, :, 0][None] > 0.5, Df, K)
    flip = K[0] < 0
    K[:, flip] *= -1
    # kx == 0 exactly with ky < 0 is the same blur as ky > 0: keep one form.
    z = (K[0] == 0) & (K[1] < 0)
    K[1, z] *= -1
    return finish(lin, rng, noise, compress), K.astype(np.float32)


# The BSD-like benchmark fills 640x480 from 481x321 BSDS photos: 1.64x.
BSD_LIKE_UPSCALE = 1.64


def render_stills_upscaled(imgs, n, P, scale, seed):
    """n motionless patches (n,P,P,3) uint8 of photos upscaled bilinearly by
    `scale`, with sensor noise, from a generator seeded with `seed`: their
    true blur is zero everywhere, so every pixel the net reports as blurred
    by more than 1 px is a false blur."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        img = imgs[rng.integers(len(imgs))]
        img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_LINEAR)
        h, w = img.shape[:2]
        y0, x0 = int(rng.integers(0, h - P + 1)), int(rng.integers(0, w - P + 1))
        out.append(finish(np.ascontiguousarray(img[y0:y0 + P, x0:x0 + P]), rng, True, False))
    return np.stack(out)


if __name__ == "__main__":
    import sys
    import time
    rng = np.random.default_rng(0)
    imgs = load_images("train")
    print(len(imgs), "train images")
    t = time.time()
    out = []
    for i in range(16):
        rgb, K = render(rng, imgs, 128)
        out.append(rgb)
    print("%.1f ms/sample" % ((time.time() - t) / 16 * 1000))
    if len(sys.argv) > 1:
        grid = np.concatenate([np.concatenate(out[r * 4:(r + 1) * 4], 1) for r in range(4)], 0)
        cv2.imwrite(sys.argv[1], grid[:, :, ::-1])
