#!/usr/bin/env python3
"""Writes the RAFT golden fixtures tests/data/raft_{small,large}_random_{weights,golden}.h5.

For each variant: torchvision's raft_V(weights=None) with seeded random weights
(default init, every bias and every BatchNorm statistic randomised, running
variances positive), each tensor quantised to a per-tensor grid q*scale with
integer q in [-31, 31] (so gzip+shuffle makes the file small and the C++ model
runs on exactly the stored values). The state dict is saved with torch.save and
converted by convert.py, which exercises the torchvision -> authors name mapping.

The golden file holds a synthetic image pair made here (a smooth multi-scale
texture, the second image the first under a small rotation+scale+sub-pixel
shift), padded as the authors do ("sintel" replicate padding to a multiple of
8), and every intermediate of a 4-iteration run, computed by calling
torchvision's submodules step by step with the authors' semantics (flow_init).
Before writing, the step-by-step run must reproduce torchvision's own forward
bit for bit, and the correlation lookup must equal the authors' bilinear
sampler (normalisation by W-1, H-1) on the same pyramid.

Sizes: 125x131 (padded 128x136, 1/8: 16x17, pyramid 16x17 / 8x8 / 4x4 / 2x2).
Smaller inputs leave the coarsest pyramid level 1 pixel tall or wide, where
both the authors' sampler and torchvision's divide by zero (W-1 = 0) and the
whole flow becomes NaN; torchvision's documented min_size (128, 128) is the
same limit. 69x94 therefore cannot serve as a golden size.

Usage: /usr/bin/python3 weights-tools/make_raft_fixtures.py [--out-dir tests/data] [--variants small,large] [--verify]
"""
import argparse
import collections
import math
import os
import sys
import tempfile

import numpy as np
import torch
import torch.nn.functional as F
import torchvision
from torchvision.models.optical_flow import raft_large, raft_small
from torchvision.models.optical_flow._utils import make_coords_grid, upsample_flow

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import convert  # noqa: E402
import h5_writer  # noqa: E402

SEED = 20240611
HEIGHT, WIDTH = 125, 131
ITERS = 4
WARM_ITERS = 2
QLEVELS = 31
# RMS of the first update's delta flow (1/8-resolution pixels) the flow head is
# scaled to: large enough that lookups land between pixels and partly outside
# the image, small enough that the window stays mostly inside after 4 updates.
TARGET_DELTA_RMS = 0.45


def sintel_pad(h, w):
    """The authors' InputPadder(mode='sintel'): [left, right, top, bottom]."""
    pad_ht = (((h // 8) + 1) * 8 - h) % 8
    pad_wd = (((w // 8) + 1) * 8 - w) % 8
    return [pad_wd // 2, pad_wd - pad_wd // 2, pad_ht // 2, pad_ht - pad_ht // 2]


def unpad(x, pad):
    ht, wd = x.shape[-2:]
    return x[..., pad[2]:ht - pad[3], pad[0]:wd - pad[1]]


# ---------------------------------------------------------------------------
# Synthetic image pair with a known smooth motion.
# ---------------------------------------------------------------------------

def texture(rng, n_waves=48, n_blobs=24):
    """A continuous RGB texture T(x, y) in [0, 255], evaluable anywhere."""
    periods = np.exp(rng.uniform(np.log(5.0), np.log(45.0), n_waves))
    angles = rng.uniform(0, np.pi, n_waves)
    kx, ky = 2 * np.pi / periods * np.cos(angles), 2 * np.pi / periods * np.sin(angles)
    phase = rng.uniform(0, 2 * np.pi, n_waves)
    amp = rng.normal(0, 1, (n_waves, 3)) * (periods[:, None] / 45.0) ** 0.5
    blob_c = rng.uniform(-10, 150, (n_blobs, 2))
    blob_s = rng.uniform(4, 18, n_blobs)
    blob_a = rng.normal(0, 2.0, (n_blobs, 3))

    def T(x, y):  # x, y: arrays of the same shape -> (..., 3)
        v = np.zeros(x.shape + (3,))
        for i in range(n_waves):
            v += np.sin(kx[i] * x + ky[i] * y + phase[i])[..., None] * amp[i]
        for i in range(n_blobs):
            r2 = (x - blob_c[i, 0]) ** 2 + (y - blob_c[i, 1]) ** 2
            v += np.exp(-r2 / (2 * blob_s[i] ** 2))[..., None] * blob_a[i]
        return 255.0 / (1.0 + np.exp(-0.45 * v))

    return T


def image_pair(rng, h, w):
    """image1(p) = T(p), image2(p) = T(M^-1 p): image1(p) ~ image2(p + f(p)) with f(p) = M p - p."""
    T = texture(rng)
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    cx, cy = (w - 1) / 2, (h - 1) / 2
    theta, scale, t = math.radians(1.2), 1.015, np.array([2.35, -1.45])
    A = scale * np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
    Ainv = np.linalg.inv(A)
    # M p = A (p - c) + c + t, so M^-1 q = A^-1 (q - c - t) + c.
    qx, qy = xs - cx - t[0], ys - cy - t[1]
    sx = Ainv[0, 0] * qx + Ainv[0, 1] * qy + cx
    sy = Ainv[1, 0] * qx + Ainv[1, 1] * qy + cy
    img1 = np.clip(np.rint(T(xs, ys)), 0, 255).astype(np.uint8)  # (h, w, 3)
    img2 = np.clip(np.rint(T(sx, sy)), 0, 255).astype(np.uint8)  # (h, w, 3)

    def true_flow(px, py):
        mx = A[0, 0] * (px - cx) + A[0, 1] * (py - cy) + cx + t[0]
        my = A[1, 0] * (px - cx) + A[1, 1] * (py - cy) + cy + t[1]
        return np.stack([mx - px, my - py])

    return img1, img2, true_flow


# ---------------------------------------------------------------------------
# Seeded random weights, quantised.
# ---------------------------------------------------------------------------

def quantise(a):
    """Nearest point of the per-tensor grid q*scale, q integer in [-31, 31].

    scale is a power of two, so every value has at most 5 significant bits and
    shuffle+gzip packs the file to about a byte per weight.
    """
    m = float(np.max(np.abs(a))) if a.size else 0.0
    if m == 0.0:
        return a.astype(np.float32)
    scale = 2.0 ** math.ceil(math.log2(m / QLEVELS))
    q = np.clip(np.rint(a / scale), -QLEVELS, QLEVELS)
    return (q * scale).astype(np.float32)


def randomise(model, gen):
    """Default init for conv weights (already seeded), random biases and BN statistics."""
    with torch.no_grad():
        for name, mod in model.named_modules():
            if isinstance(mod, torch.nn.Conv2d) and mod.bias is not None:
                bound = 1.0 / math.sqrt(mod.weight[0].numel())
                mod.bias.copy_((torch.rand(mod.bias.shape, generator=gen) * 2 - 1) * bound)
            if isinstance(mod, torch.nn.BatchNorm2d):
                c = mod.num_features
                mod.weight.copy_(torch.rand(c, generator=gen) * 1.0 + 0.5)
                mod.bias.copy_((torch.rand(c, generator=gen) * 2 - 1) * 0.3)
                mod.running_mean.copy_((torch.rand(c, generator=gen) * 2 - 1) * 0.4)
                mod.running_var.copy_(torch.rand(c, generator=gen) * 1.5 + 0.5)


def quantise_model(model):
    with torch.no_grad():
        for k, v in model.state_dict().items():
            if v.dtype.is_floating_point:
                v.copy_(torch.from_numpy(quantise(v.numpy())))


# ---------------------------------------------------------------------------
# RAFT, step by step, with the authors' semantics.
# ---------------------------------------------------------------------------

def authors_bilinear_sampler(img, coords):
    """princeton-vl/RAFT core/utils/utils.py bilinear_sampler semantics (independent of torchvision's)."""
    H, W = img.shape[-2:]
    xgrid, ygrid = coords.split([1, 1], dim=-1)
    xgrid = 2 * xgrid / (W - 1) - 1
    ygrid = 2 * ygrid / (H - 1) - 1
    return F.grid_sample(img, torch.cat([xgrid, ygrid], dim=-1), align_corners=True)


def authors_lookup(pyramid, coords, radius):
    """The authors' CorrBlock.__call__: window offsets (dy, dx) added to (x, y) as they do."""
    r = radius
    b, _, h1, w1 = coords.shape
    c = coords.permute(0, 2, 3, 1)
    out = []
    for i, corr in enumerate(pyramid):
        dx = torch.linspace(-r, r, 2 * r + 1)
        dy = torch.linspace(-r, r, 2 * r + 1)
        delta = torch.stack(torch.meshgrid(dy, dx, indexing="ij"), dim=-1)
        centroid = c.reshape(b * h1 * w1, 1, 1, 2) / 2 ** i
        s = authors_bilinear_sampler(corr, centroid + delta.view(1, 2 * r + 1, 2 * r + 1, 2))
        out.append(s.view(b, h1, w1, -1))
    return torch.cat(out, dim=-1).permute(0, 3, 1, 2).contiguous().float()


def run_steps(model, im1, im2, iters, flow_init=None, rec=None, check_lookup=True):
    """im1, im2: (1, 3, Hp, Wp) normalised to [-1, 1]. Returns the list of flow_up (1, 2, Hp, Wp).

    check_lookup: require torchvision's correlation lookup to equal the
    authors' sampler bit for bit (the fixtures' own check; the audit-trace
    comparison skips it, as its inputs are not chosen for it)."""
    rec = rec if rec is not None else {}
    fmaps = model.feature_encoder(torch.cat([im1, im2], dim=0))  # (2, fnet_dim, Hp/8, Wp/8)
    fmap1, fmap2 = torch.chunk(fmaps, chunks=2, dim=0)
    model.corr_block.build_pyramid(fmap1, fmap2)
    ctx = model.context_encoder(im1)  # (1, hidden+context, Hp/8, Wp/8)
    hdim = model.update_block.hidden_state_size
    net, inp = torch.split(ctx, [hdim, ctx.shape[1] - hdim], dim=1)
    net, inp = torch.tanh(net), F.relu(inp)
    rec["fmap1"], rec["fmap2"], rec["net0"], rec["inp"] = fmap1[0], fmap2[0], net[0], inp[0]
    for lvl, c in enumerate(model.corr_block.corr_pyramid):
        rec["corr_level%d" % lvl] = c[:, 0]  # (Hp/8*Wp/8, h_l, w_l)
    _, _, h8, w8 = fmap1.shape
    coords0 = make_coords_grid(1, h8, w8)  # (1, 2, Hp/8, Wp/8), x then y
    coords1 = make_coords_grid(1, h8, w8)
    if flow_init is not None:
        coords1 = coords1 + flow_init
    ups = []
    for k in range(iters):
        corr = model.corr_block.index_pyramid(centroids_coords=coords1)  # (1, L*(2r+1)^2, Hp/8, Wp/8)
        ref = authors_lookup(model.corr_block.corr_pyramid, coords1, model.corr_block.radius) if check_lookup else corr
        if not torch.equal(corr, ref):
            raise SystemExit("make_raft_fixtures: torchvision's lookup differs from the authors' sampler "
                             "(max %g) at iteration %d" % ((corr - ref).abs().max(), k))
        flow = coords1 - coords0
        net, delta = model.update_block(net, inp, corr, flow)
        coords1 = coords1 + delta
        mask = None if model.mask_predictor is None else model.mask_predictor(net)  # (1, 576, Hp/8, Wp/8), x0.25
        up = upsample_flow(flow=coords1 - coords0, up_mask=mask)  # (1, 2, Hp, Wp)
        rec["iter%d_corr" % k] = corr[0]
        rec["iter%d_net" % k] = net[0]
        rec["iter%d_delta_flow" % k] = delta[0]
        rec["iter%d_flow_lowres" % k] = (coords1 - coords0)[0]
        if mask is not None:
            rec["iter%d_mask" % k] = mask[0]
        rec["iter%d_flow_up" % k] = up[0]
        ups.append(up)
    return ups


def normalise(img_u8):
    """(H, W, 3) uint8 -> (1, 3, H, W) float32, 2*(x/255)-1 as the authors do."""
    t = torch.from_numpy(img_u8).permute(2, 0, 1).float()[None]
    return 2 * (t / 255.0) - 1.0


def build_model(variant, seed):
    torch.manual_seed(seed)
    model = (raft_small if variant == "small" else raft_large)(weights=None)
    model.eval()
    gen = torch.Generator().manual_seed(seed + 1)
    randomise(model, gen)
    return model


def scale_flow_head(model, im1, im2):
    """Scale the last flow-head conv so the first update has RMS TARGET_DELTA_RMS."""
    rec = {}
    run_steps(model, im1, im2, 1, rec=rec)
    rms = float(rec["iter0_delta_flow"].pow(2).mean().sqrt())
    f = TARGET_DELTA_RMS / max(rms, 1e-12)
    with torch.no_grad():
        model.update_block.flow_head.conv2.weight.mul_(f)
        model.update_block.flow_head.conv2.bias.mul_(f)
    return rms


def make_variant(variant, out_dir, seed):
    rng = np.random.default_rng(seed)
    img1, img2, true_flow = image_pair(rng, HEIGHT, WIDTH)
    pad = sintel_pad(HEIGHT, WIDTH)
    t1, t2 = normalise(img1), normalise(img2)
    p1 = F.pad(t1, pad, mode="replicate")  # (1, 3, Hp, Wp)
    p2 = F.pad(t2, pad, mode="replicate")
    hp, wp = p1.shape[-2:]
    assert hp % 8 == 0 and wp % 8 == 0 and min(hp, wp) >= 128

    model = build_model(variant, seed)
    with torch.no_grad():
        rms0 = scale_flow_head(model, p1, p2)
    quantise_model(model)

    # Save (torchvision names, zip container) and convert: the committed weights
    # come out of the converter, so the name mapping is part of what is tested.
    weights_path = os.path.join(out_dir, "raft_%s_random_weights.h5" % variant)
    with tempfile.TemporaryDirectory() as td:
        ckpt = os.path.join(td, "raft_%s_random_torchvision.pth" % variant)
        torch.save(model.state_dict(), ckpt)
        convert.convert_raft(ckpt, weights_path, compress=True,
                             extra_attrs={"fixture_seed": seed, "fixture_quantisation": "q*scale, |q|<=31"})
    check_weights_file(model, weights_path, variant)

    with torch.no_grad():
        rec = {}
        ups = run_steps(model, p1, p2, ITERS, rec=rec)
        tv = model(p1, p2, num_flow_updates=ITERS)
        for k, (a, b) in enumerate(zip(ups, tv)):
            if not torch.equal(a, b):
                raise SystemExit("make_raft_fixtures: step-by-step run differs from torchvision's forward at "
                                 "iteration %d (max %g)" % (k, (a - b).abs().max()))
        flow = unpad(ups[-1], pad)[0]  # (2, H, W)

        # Warm start: the true motion sampled at the 1/8-resolution pixel centres, in 1/8 pixels.
        h8, w8 = hp // 8, wp // 8
        gy, gx = np.mgrid[0:h8, 0:w8].astype(np.float64)
        cx = gx * 8 + 3.5 - pad[0]  # full-res, unpadded x of each 8x8 cell centre
        cy = gy * 8 + 3.5 - pad[2]
        warm_init = torch.from_numpy((true_flow(cx, cy) / 8.0).astype(np.float32))[None]  # (1, 2, Hp/8, Wp/8)
        warm_ups = run_steps(model, p1, p2, WARM_ITERS, flow_init=warm_init)
        flow_warm = unpad(warm_ups[-1], pad)[0]  # (2, H, W)

    for k, v in rec.items():
        if not torch.isfinite(v).all():
            raise SystemExit("make_raft_fixtures: %s has non-finite values" % k)
    data = collections.OrderedDict()
    data["image1"] = img1
    data["image2"] = img2
    for k, v in rec.items():
        data[k] = v.contiguous().numpy().astype(np.float32)
    data["flow"] = flow.contiguous().numpy()
    data["warm_init"] = warm_init[0].numpy()
    data["flow_warm"] = flow_warm.contiguous().numpy()
    attrs = dict(variant=variant, iters=ITERS, height=HEIGHT, width=WIDTH, pad_left=pad[0], pad_right=pad[1],
                 pad_top=pad[2], pad_bottom=pad[3], seed=seed, warm_iters=WARM_ITERS,
                 torch_version=torch.__version__, torchvision_version=torchvision.__version__,
                 weights_file=os.path.basename(weights_path),
                 generator="weights-tools/make_raft_fixtures.py")
    golden_path = os.path.join(out_dir, "raft_%s_random_golden.h5" % variant)
    h5_writer.write_h5(golden_path, attrs, data, compress=True)
    fl = data["iter%d_flow_lowres" % (ITERS - 1)]
    print("raft-%s: delta rms per iteration %s" % (variant, " ".join(
        "%.3f" % float(np.sqrt(np.mean(data["iter%d_delta_flow" % k] ** 2))) for k in range(ITERS))))
    print("raft-%s: delta rms before scaling %.3g; final low-res |flow| mean %.3f max %.3f; wrote %s (%d KB), %s (%d KB)"
          % (variant, rms0, np.abs(fl).mean(), np.abs(fl).max(), weights_path, os.path.getsize(weights_path) // 1024,
             golden_path, os.path.getsize(golden_path) // 1024))


def check_weights_file(model, path, variant):
    """The converted file must hold exactly the model's (quantised) tensors under the mapped names."""
    import h5py
    with h5py.File(path, "r") as f:
        stored = {k: f[k][()] for k in f.keys()}
    used = set()
    for k, v in model.state_dict().items():
        if k.endswith("num_batches_tracked"):
            continue
        for n in convert.torchvision_to_authors(k, variant):
            if n not in stored or not np.array_equal(stored[n], v.numpy()):
                raise SystemExit("make_raft_fixtures: %s does not hold %s as %s" % (path, k, n))
            used.add(n)
    if used != set(stored):
        raise SystemExit("make_raft_fixtures: %s has unexpected tensors %s" % (path, sorted(set(stored) - used)[:3]))


VERIFY_SKIP = 4  # exit status of --verify when this torch is not the one the fixtures were made with


def verify(committed_dir, variants, seed):
    """Regenerates into a temporary folder and compares with the committed files.

    With the same torch/torchvision, weights, images and attributes must be
    identical and activations equal within 1e-4 of their scale (another CPU
    may take other vector paths inside torch). With another torch version the
    check is skipped (status VERIFY_SKIP).
    """
    import h5py
    for v in variants:
        g = os.path.join(committed_dir, "raft_%s_random_golden.h5" % v)
        if not os.path.exists(g):
            print("make_raft_fixtures: verify: %s is missing" % g)
            return 1
        with h5py.File(g, "r") as f:
            made_with = (f.attrs.get("torch_version"), f.attrs.get("torchvision_version"))
        if made_with != (str(torch.__version__), str(torchvision.__version__)):
            print("make_raft_fixtures: verify skipped: fixtures made with torch %s / torchvision %s, this is %s / %s"
                  % (made_with + (torch.__version__, torchvision.__version__)))
            return VERIFY_SKIP
    problems, inexact = [], []
    with tempfile.TemporaryDirectory() as td:
        for v in variants:
            make_variant(v, td, seed)
            for kind in ("weights", "golden"):
                name = "raft_%s_random_%s.h5" % (v, kind)
                with h5py.File(os.path.join(td, name), "r") as a, h5py.File(os.path.join(committed_dir, name), "r") as b:
                    if sorted(a.keys()) != sorted(b.keys()):
                        problems.append("%s: dataset names differ" % name)
                    for k in a.keys():
                        if k not in b:
                            continue
                        x, y = a[k][()], b[k][()]
                        if np.array_equal(x, y):
                            continue
                        # Weights and images must match exactly; activations may move in the last
                        # bits on another CPU (different vector paths inside torch).
                        d = float(np.max(np.abs(x.astype(np.float64) - y))) if x.shape == y.shape else np.inf
                        tol = 0.0 if (kind == "weights" or x.dtype == np.uint8) else 1e-4 * max(1.0, float(np.max(np.abs(y))))
                        if d > tol:
                            problems.append("%s: %s differs (max %g, allowed %g)" % (name, k, d, tol))
                        else:
                            inexact.append(k)
                    for k in set(a.attrs) | set(b.attrs):
                        if k not in a.attrs or k not in b.attrs or a.attrs[k] != b.attrs[k]:
                            problems.append("%s: attribute %s differs" % (name, k))
    if problems:
        print("make_raft_fixtures: verify: the committed fixtures are not what the generator makes: "
              + "; ".join(problems[:6]))
        return 1
    print("make_raft_fixtures: verify: committed fixtures regenerate %s (%s)" % (
        "identically" if not inexact else "within 1e-4 relative (%d datasets not bit-identical)" % len(inexact),
        ", ".join(variants)))
    return 0


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out-dir", default=os.path.join(os.path.dirname(HERE), "tests", "data"))
    ap.add_argument("--variants", default="small,large")
    ap.add_argument("--seed", type=int, default=SEED)
    ap.add_argument("--verify", action="store_true",
                    help="regenerate into a temporary folder and compare with the files in --out-dir")
    args = ap.parse_args()
    torch.set_num_threads(2)
    variants = args.variants.split(",")
    if args.verify:
        sys.exit(verify(args.out_dir, variants, args.seed))
    os.makedirs(args.out_dir, exist_ok=True)
    for v in variants:
        make_variant(v, args.out_dir, args.seed)


if __name__ == "__main__":
    main()
