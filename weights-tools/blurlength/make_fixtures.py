"""PyTorch reference of the blur-length model for the C++ parity test.

Given a weight file (the export of export.py, e.g. the committed
weights/blurlength.h5), writes OUT.h5 with a seeded procedural RGB image, the
sample points, every stage of the numpy/PyTorch pipeline (grey, resampled
patches, normalised patches and contrasts, each layer's output as (n*C, h, w)
in float64-computed float32, the logits and the decoded length, spread and
confidence). tests/test_blur_length.cpp compares the C++ engine with it
tensor by tensor.

  /usr/bin/python3 weights-tools/blurlength/make_fixtures.py WEIGHTS.h5 OUT.h5
  /usr/bin/python3 weights-tools/blurlength/make_fixtures.py --random VARIANT WEIGHTS_OUT.h5

The second form writes a seeded-random net of VARIANT (batch-norm statistics
included, so the engine's folding is exercised): the parity test of a
variant that is not the shipped one.
"""
import os
import sys

import h5py
import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(HERE, ".."))
import h5_writer  # noqa: E402
import model as M  # noqa: E402
import patches as PT  # noqa: E402


def load_net(path):
    """A BlurLengthNet from an export; the zero conv biases the engine's
    layer format carries beside batch norm are checked and dropped."""
    with h5py.File(path, "r") as f:
        if f.attrs.get("model") not in ("blurlength", b"blurlength"):
            raise SystemExit("%s is not a blurlength weight file" % path)
        variant = f.attrs.get("variant")
        variant = variant.decode() if isinstance(variant, bytes) else str(variant)
    if variant not in M.VARIANTS:
        raise SystemExit("%s: unknown blurlength variant %r" % (path, variant))
    net = M.BlurLengthNet(variant)
    want = net.state_dict()
    st = {}
    with h5py.File(path, "r") as f:
        try:
            arrays = M.from_engine_tensors(variant, {k: np.asarray(f[k], np.float32) for k in f.keys()})
        except (ValueError, KeyError) as e:  # an untied or missing pooled layer: one line, like the refusals below
            raise SystemExit("%s: %s" % (path, e))
    for k, a in arrays.items():
        if k not in want:
            if k.endswith(".conv.bias") and not np.any(a):
                continue
            raise SystemExit("unexpected tensor %s" % k)
        st[k] = torch.from_numpy(a)
    for k in want:
        if k.endswith("num_batches_tracked"):
            st[k] = want[k]
    net.load_state_dict(st)
    return net.eval()


def procedural_rgb(rng, H, W):
    """Smooth value noise plus hard-edged rectangles and discs: texture at
    every scale, no file needed."""
    img = np.zeros((H, W, 3), np.float64)
    for cell in (32, 12, 5):
        g = rng.random((H // cell + 2, W // cell + 2, 3))
        ys, xs = np.arange(H) / cell, np.arange(W) / cell
        y0, x0 = ys.astype(int), xs.astype(int)
        fy, fx = (ys - y0)[:, None, None], (xs - x0)[None, :, None]
        a = g[y0][:, x0]
        b = g[y0][:, x0 + 1]
        c = g[y0 + 1][:, x0]
        d = g[y0 + 1][:, x0 + 1]
        img += (a * (1 - fx) + b * fx) * (1 - fy) + (c * (1 - fx) + d * fx) * fy
    img /= 3
    yy, xx = np.mgrid[0:H, 0:W]
    for _ in range(12):
        cx, cy, r = rng.uniform(0, W), rng.uniform(0, H), rng.uniform(3, 15)
        img[(xx - cx) ** 2 + (yy - cy) ** 2 < r * r] = rng.random(3)
        x0, y0 = rng.integers(0, W - 10), rng.integers(0, H - 10)
        img[y0:y0 + rng.integers(3, 20), x0:x0 + rng.integers(3, 20)] = rng.random(3)
    return np.clip(img * 255 + 0.5, 0, 255).astype(np.uint8)


def random_export(variant, out):
    import export
    torch.manual_seed(7)
    net = M.BlurLengthNet(variant)
    with torch.no_grad():
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.2, 0.2)
                m.running_var.uniform_(0.5, 2.0)
                m.weight.uniform_(0.5, 1.5)
                m.bias.uniform_(-0.2, 0.2)
    export.export(net.eval(), out, {"train_step": 0, "note": "seeded random weights for the parity test"})


def main():
    if len(sys.argv) == 4 and sys.argv[1] == "--random":
        return random_export(sys.argv[2], sys.argv[3])
    if len(sys.argv) != 3:
        sys.exit("usage: make_fixtures.py WEIGHTS.h5 OUT.h5 | --random VARIANT WEIGHTS_OUT.h5")
    torch.manual_seed(0)
    rng = np.random.default_rng(2024)
    H, W = 100, 120
    rgb = procedural_rgb(rng, H, W)
    n = 7
    # Five inside, two whose patches run off the image (the clamped border).
    cx = np.concatenate([rng.uniform(35, W - 35, 5), [3.0, W - 2.5]])
    cy = np.concatenate([rng.uniform(35, H - 35, 5), [50.0, 4.25]])
    th = rng.uniform(-np.pi, np.pi, n)
    # float32 as stored: both sides compute cos/sin and coordinates in double from these.
    cx, cy, th = cx.astype(np.float32), cy.astype(np.float32), th.astype(np.float32)
    g = PT.grey(rgb)
    net = load_net(sys.argv[1]).double()
    raw = PT.resample(g, cx, cy, th, net.across)
    x, contrast = PT.normalise(raw)
    blobs = {}
    with torch.no_grad():
        lg = net(torch.from_numpy(x.astype(np.float64))[:, None], blobs)
        e, sd, conf = M.decode(lg)
    out = {"rgb": rgb, "grey": g, "cx": cx, "cy": cy, "theta": th, "patches_raw": raw, "patches": x, "contrast": contrast,
           "logits": lg.numpy().astype(np.float32), "length": e.numpy().astype(np.float32),
           "spread": sd.numpy().astype(np.float32), "confidence": conf.numpy().astype(np.float32)}
    for k, v in blobs.items():
        a = v.numpy()
        out["blob." + k] = a.reshape(a.shape[0] * a.shape[1], a.shape[2], a.shape[3]).astype(np.float32)
    h5_writer.write_h5(sys.argv[2], {"weights": os.path.abspath(sys.argv[1]), "n": n}, out)


if __name__ == "__main__":
    main()
