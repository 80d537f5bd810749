"""The blur-length model's input: a grey patch resampled along a direction.

This file is the definition that models/blurlength.cpp and
kernels/resample_along implement in C++ (the parity test compares them).

Geometry (image axes: x to the right, y down; angles in radians from +x
towards +y). A patch of ACROSS x ALONG = 16 x 64 samples is centred on the
point (cx, cy); sample (j, k) reads the image at
    x = cx + a_k cos(th) - b_j sin(th),   y = cy + a_k sin(th) + b_j cos(th)
with a_k = k - (ALONG - 1)/2 (along the direction) and b_j = j - (ACROSS - 1)/2
(across it), one image pixel apart. Bilinear interpolation, coordinates
clamped to [0, W-1] x [0, H-1] (the border pixel repeats).

Grey: g = (0.299 R + 0.587 G + 0.114 B) / 255 on the 8-bit sRGB values.
Normalisation: per patch, (g - mean) / (std + NORM_EPS) with the population
std; the std itself is the patch's contrast (too little: "not measurable").
"""
import numpy as np

ACROSS = 16  # v2's; each variant's own is model.VARIANTS[variant][1]
ALONG = 64
NORM_EPS = 0.01
# Length bins: 0, 0.5, ..., L_MAX px; the decoded length is their expectation.
BIN_STEP = 0.5
L_MAX = 20.0
BINS = np.arange(0.0, L_MAX + 1e-9, BIN_STEP, dtype=np.float32)  # (41,)


def grey(rgb_u8):
    """(H,W,3) uint8 RGB -> (H,W) float32 in [0,1]."""
    r = rgb_u8.astype(np.float32)
    return ((0.299 * r[..., 0] + 0.587 * r[..., 1] + 0.114 * r[..., 2]) / 255.0).astype(np.float32)


def offsets(across=ACROSS):
    a = np.arange(ALONG, dtype=np.float64) - (ALONG - 1) / 2.0
    b = np.arange(across, dtype=np.float64) - (across - 1) / 2.0
    return a, b


def resample(g, cx, cy, th, across=ACROSS):
    """g (H,W) float32; cx, cy, th (N,) -> (N, across, ALONG) float32. The
    middle rows of a wider patch are the narrower patch (same offsets)."""
    cx, cy, th = (np.atleast_1d(np.asarray(v, np.float64)) for v in (cx, cy, th))
    H, W = g.shape
    a, b = offsets(across)
    c, s = np.cos(th)[:, None, None], np.sin(th)[:, None, None]
    A, B = a[None, None, :], b[None, :, None]
    x = cx[:, None, None] + A * c - B * s
    y = cy[:, None, None] + A * s + B * c
    x = np.clip(x, 0.0, W - 1.0)
    y = np.clip(y, 0.0, H - 1.0)
    x0 = np.floor(x).astype(np.int64)
    y0 = np.floor(y).astype(np.int64)
    fx = (x - x0).astype(np.float32)
    fy = (y - y0).astype(np.float32)
    x1 = np.minimum(x0 + 1, W - 1)
    y1 = np.minimum(y0 + 1, H - 1)
    top = g[y0, x0] * (1 - fx) + g[y0, x1] * fx
    bot = g[y1, x0] * (1 - fx) + g[y1, x1] * fx
    return (top * (1 - fy) + bot * fy).astype(np.float32)


def normalise(p):
    """(N, ACROSS, ALONG) -> normalised patches and their contrast (N,)."""
    p = p.astype(np.float32)
    m = p.mean(axis=(1, 2), keepdims=True)
    sd = np.sqrt(((p - m) ** 2).mean(axis=(1, 2), keepdims=True))
    return ((p - m) / (sd + NORM_EPS)).astype(np.float32), sd[:, 0, 0]


def two_hot(L):
    """Soft targets (N, len(BINS)): the mass split between the two bins around L."""
    L = np.clip(np.asarray(L, np.float64), 0.0, L_MAX)
    pos = L / BIN_STEP
    i0 = np.floor(pos).astype(np.int64)
    w1 = pos - i0
    i1 = np.minimum(i0 + 1, len(BINS) - 1)
    t = np.zeros((len(L), len(BINS)), np.float32)
    t[np.arange(len(L)), i0] += (1 - w1).astype(np.float32)
    t[np.arange(len(L)), i1] += w1.astype(np.float32)
    return t
