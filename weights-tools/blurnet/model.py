"""PyTorch re-implementation of the per-pixel linear blur classifier FCN of
Gong et al., "From Motion Blur to Motion Flow", CVPR 2017 (Caffe deploy net).

Caffe semantics kept exactly, because the C++ engine and convert_caffe.py
mirror this module layer by layer:
  * max pooling 2x2/2 in ceil mode (Caffe's pooling output size rule),
  * Deconvolution = ConvTranspose2d without bias, weight (in_c, out_c, k, k),
  * Crop(bottom, reference, offset) = bottom[..., o:o+Hr, o:o+Wr],
  * the skip branches scale pool3 by 0.01 and pool2 by 0.0001 before their
    1x1 "score" convolutions.

Training detail (not an architecture change): a 1e-4 input scale makes Adam
need ~1e4 steps before a skip branch matters, so the trainable parameter of
score_pool{2,3} holds scale * W_caffe (the scale folded in) and forward() does
not multiply. state_dict_caffe() divides it back out, so the exported tensors
are the Caffe weights that reproduce this module's output under the Caffe
scales. The C++ net and the fixtures always use the Caffe form.

Crop validity (checked for every H in 1..4096 by `python3 model.py --check`):
with pad 30 on conv1 the upscore_pool2 output is >= H + 9 for every input
that survives the valid convolutions, so the final crop at offset 9 is always
inside; the skip crops at offsets 2 and 4 likewise. The smallest input side is
MIN_SIDE (below it conv5/score_fr would be empty); no input padding is needed.
"""
import math

import torch
import torch.nn as nn
import torch.nn.functional as F

MEAN_BGR = (111.64, 113.53, 93.96)
ORIGINAL_WIDTHS = (96, 256, 512, 512, 1024)
SLIM_WIDTHS = (32, 64, 128, 128, 256)
SKIP_SCALE_POOL3 = 0.01
SKIP_SCALE_POOL2 = 0.0001


def pool_ceil(n):
    """Caffe MaxPool 2x2 stride 2 output size: ceil((n - 2) / 2) + 1."""
    return int(math.ceil((n - 2) / 2.0)) + 1


def sizes(h):
    """Spatial side of every blob for an input side h (None when a blob is empty)."""
    s = {}
    s["conv1"] = h + 60 - 7 + 1
    s["pool1"] = pool_ceil(s["conv1"])
    s["conv2"] = s["pool1"] - 4
    if s["conv2"] < 1:
        return None
    s["pool2"] = pool_ceil(s["conv2"])
    s["conv3"] = s["pool2"] - 2
    if s["conv3"] < 1:
        return None
    s["pool3"] = pool_ceil(s["conv3"])
    s["conv4"] = s["pool3"] - 2
    if s["conv4"] < 1:
        return None
    s["pool4"] = pool_ceil(s["conv4"])
    s["conv5"] = s["pool4"] - 2
    if s["conv5"] < 1:
        return None
    s["score_fr"] = s["conv5"]
    s["upscore2"] = (s["score_fr"] - 1) * 2 + 4
    s["upscore_pool3"] = (s["upscore2"] - 1) * 2 + 4
    s["upscore_pool2"] = (s["upscore_pool3"] - 1) * 4 + 8
    ok = (s["pool3"] >= s["upscore2"] + 2 and s["pool2"] >= s["upscore_pool3"] + 4
          and s["upscore_pool2"] >= h + 9)
    s["crops_ok"] = ok
    return s


def min_side():
    for h in range(1, 512):
        s = sizes(h)
        if s is not None and s["crops_ok"]:
            return h
    raise RuntimeError("no valid input size")


MIN_SIDE = None  # filled in lazily by min_side(); kept as a name for docs


def crop(x, ref_hw, offset):
    h, w = ref_hw
    assert x.shape[2] >= offset + h and x.shape[3] >= offset + w, (x.shape, ref_hw, offset)
    return x[:, :, offset:offset + h, offset:offset + w]


def bilinear_deconv_(weight):
    """FCN's bilinear initialisation: identity across channels, bilinear in space."""
    in_c, out_c, k, _ = weight.shape
    factor = (k + 1) // 2
    center = factor - 1 if k % 2 == 1 else factor - 0.5
    og = torch.arange(k, dtype=torch.float32)
    filt1 = 1 - (og - center).abs() / factor
    filt = filt1[:, None] * filt1[None, :]
    with torch.no_grad():
        weight.zero_()
        for c in range(min(in_c, out_c)):
            weight[c, c] = filt


def deconv_k2s(x, weight, s):
    """ConvTranspose2d(kernel 2s, stride s, no bias) as a 2x2 convolution over
    the 1-padded input followed by pixel_shuffle(s). Exact (same sums, other
    order); it exists because this torch build runs ConvTranspose2d and its
    backward through slow reference loops while conv2d goes through oneDNN.
    Output o = s*q + r gets x[q-m] * w[r + s*m] for m in {0, 1}."""
    cin, cout, k, _ = weight.shape
    assert k == 2 * s
    w6 = weight.view(cin, cout, 2, s, 2, s).flip(2, 4)          # (cin, cout, a, ry, b, rx)
    w2 = w6.permute(1, 3, 5, 0, 2, 4).reshape(cout * s * s, cin, 2, 2)
    y = F.conv2d(F.pad(x, (1, 1, 1, 1)), w2)                      # (N, cout*s*s, n+1, n+1)
    return F.pixel_shuffle(y, s)                                  # (N, cout, s(n+1), s(n+1))


class BlurNet(nn.Module):
    def __init__(self, widths=SLIM_WIDTHS, n_u=27, n_v=53, fold_skip_scales=True):
        super().__init__()
        c1, c2, c3, c4, c5 = widths
        self.widths = tuple(widths)
        self.n_u, self.n_v = n_u, n_v
        n = n_u + n_v
        self.fold = fold_skip_scales
        self.fast_deconv = True
        self.conv1 = nn.Conv2d(3, c1, 7, padding=30)
        self.conv2 = nn.Conv2d(c1, c2, 5)
        self.conv3 = nn.Conv2d(c2, c3, 3)
        self.conv4 = nn.Conv2d(c3, c4, 3)
        self.conv5 = nn.Conv2d(c4, c5, 3)
        self.score_fr = nn.Conv2d(c5, n, 1)
        self.upscore2 = nn.ConvTranspose2d(n, n, 4, stride=2, bias=False)
        self.score_pool3 = nn.Conv2d(c3, n, 1)
        self.upscore_pool3 = nn.ConvTranspose2d(n, n, 4, stride=2, bias=False)
        self.score_pool2 = nn.Conv2d(c2, n, 1)
        self.upscore_pool2 = nn.ConvTranspose2d(n, n, 8, stride=4, bias=False)
        self.register_buffer("mean_bgr", torch.tensor(MEAN_BGR).view(1, 3, 1, 1))
        self._init()

    def _init(self):
        for m in [self.conv1, self.conv2, self.conv3, self.conv4, self.conv5]:
            nn.init.kaiming_normal_(m.weight, nonlinearity="relu")
            nn.init.zeros_(m.bias)
        # Input is 0-255 minus mean (std ~60): keep conv1 activations O(1).
        with torch.no_grad():
            self.conv1.weight.mul_(1.0 / 60.0)
        for m in [self.score_fr, self.score_pool3, self.score_pool2]:
            nn.init.normal_(m.weight, std=0.01)
            nn.init.zeros_(m.bias)
        for m in [self.upscore2, self.upscore_pool3, self.upscore_pool2]:
            bilinear_deconv_(m.weight)

    def _deconv(self, m, x, s):
        return deconv_k2s(x, m.weight, s) if self.fast_deconv else m(x)

    def forward_phases(self, x, phases):
        """Training forward that evaluates upscore_pool2 only at output pixels
        (y, x) with (y % 4, x % 4) in `phases`: for each phase (py, px) a tensor
        (N, n, ceil((H-py)/4), ceil((W-px)/4)) equal to forward(x)[..., py::4, px::4].

        The last deconvolution is 8x8 stride 4, so each output phase is one
        2x2 convolution of its input (deconv_k2s); computing a few phases
        instead of the full, cropped map is what makes CPU training affordable
        (the full-resolution 80-channel tensors dominate the step otherwise)."""
        H, W = x.shape[2], x.shape[3]
        fuse = self._trunk(x)
        w = self.upscore_pool2.weight
        cin, cout, k, _ = w.shape
        s = 4
        w6 = w.view(cin, cout, 2, s, 2, s).flip(2, 4)                   # (cin, cout, a, ry, b, rx)
        xp = F.pad(fuse, (1, 1, 1, 1))
        out = []
        for py, px in phases:
            # Output row y = 4j + py is upscore_pool2 row o = y + 9 = 4q + r.
            ry, rx = (py + 9) % 4, (px + 9) % 4
            qy, qx = (py + 9 - ry) // 4, (px + 9 - rx) // 4
            jy, jx = (H - py + 3) // 4, (W - px + 3) // 4
            w2 = w6[:, :, :, ry, :, rx].permute(1, 0, 2, 3)            # (cout, cin, 2, 2)
            xs = xp[:, :, qy:qy + jy + 1, qx:qx + jx + 1]
            out.append(F.conv2d(xs, w2))                                  # (N, cout, jy, jx)
        return out

    def _trunk(self, x):
        """Everything before upscore_pool2: returns fuse_pool2."""
        c1 = F.max_pool2d(F.relu(self.conv1(x)), 2, 2, ceil_mode=True)
        p2 = F.max_pool2d(F.relu(self.conv2(c1)), 2, 2, ceil_mode=True)
        p3 = F.max_pool2d(F.relu(self.conv3(p2)), 2, 2, ceil_mode=True)
        p4 = F.max_pool2d(F.relu(self.conv4(p3)), 2, 2, ceil_mode=True)
        sf = self.score_fr(F.relu(self.conv5(p4)))
        up2 = self._deconv(self.upscore2, sf, 2)
        s3 = SKIP_SCALE_POOL3 if not self.fold else 1.0
        s2 = SKIP_SCALE_POOL2 if not self.fold else 1.0
        f3 = up2 + crop(self.score_pool3(p3 * s3), up2.shape[2:], 2)
        up3 = self._deconv(self.upscore_pool3, f3, 2)
        return up3 + crop(self.score_pool2(p2 * s2), up3.shape[2:], 4)

    def forward(self, x, return_blobs=False):
        """x: (N,3,H,W) BGR 0-255 minus mean. Returns logits (N, n_u+n_v, H, W)."""
        H, W = x.shape[2], x.shape[3]
        b = {}
        b["conv1"] = F.relu(self.conv1(x))
        b["pool1"] = F.max_pool2d(b["conv1"], 2, 2, ceil_mode=True)
        b["conv2"] = F.relu(self.conv2(b["pool1"]))
        b["pool2"] = F.max_pool2d(b["conv2"], 2, 2, ceil_mode=True)
        b["conv3"] = F.relu(self.conv3(b["pool2"]))
        b["pool3"] = F.max_pool2d(b["conv3"], 2, 2, ceil_mode=True)
        b["conv4"] = F.relu(self.conv4(b["pool3"]))
        b["pool4"] = F.max_pool2d(b["conv4"], 2, 2, ceil_mode=True)
        b["conv5"] = F.relu(self.conv5(b["pool4"]))
        b["score_fr"] = self.score_fr(b["conv5"])
        b["upscore2"] = self._deconv(self.upscore2, b["score_fr"], 2)
        s3 = SKIP_SCALE_POOL3 if not self.fold else 1.0
        s2 = SKIP_SCALE_POOL2 if not self.fold else 1.0
        b["score_pool3"] = self.score_pool3(b["pool3"] * s3)
        b["score_pool3c"] = crop(b["score_pool3"], b["upscore2"].shape[2:], 2)
        b["fuse_pool3"] = b["upscore2"] + b["score_pool3c"]
        b["upscore_pool3"] = self._deconv(self.upscore_pool3, b["fuse_pool3"], 2)
        b["score_pool2"] = self.score_pool2(b["pool2"] * s2)
        b["score_pool2c"] = crop(b["score_pool2"], b["upscore_pool3"].shape[2:], 4)
        b["fuse_pool2"] = b["upscore_pool3"] + b["score_pool2c"]
        b["upscore_pool2"] = self._deconv(self.upscore_pool2, b["fuse_pool2"], 4)
        b["score"] = crop(b["upscore_pool2"], (H, W), 9)
        if return_blobs:
            return b["score"], b
        return b["score"]

    def state_dict_caffe(self):
        """Tensors in the Caffe form (skip scales NOT folded), float32, CPU."""
        sd = {k: v.detach().float().cpu().clone() for k, v in self.state_dict().items() if k != "mean_bgr"}
        if self.fold:
            sd["score_pool3.weight"] /= SKIP_SCALE_POOL3
            sd["score_pool2.weight"] /= SKIP_SCALE_POOL2
        return sd

    def load_state_dict_caffe(self, sd):
        sd = {k: torch.as_tensor(v).clone() for k, v in sd.items()}
        if self.fold:
            sd["score_pool3.weight"] = sd["score_pool3.weight"] * SKIP_SCALE_POOL3
            sd["score_pool2.weight"] = sd["score_pool2.weight"] * SKIP_SCALE_POOL2
        sd["mean_bgr"] = self.mean_bgr.clone()
        self.load_state_dict(sd)


def load_h5(path):
    """A shutterscope blur-net HDF5 file (Caffe form) -> (BlurNet, u table,
    v table, file attributes). Needs h5py (python3-h5py)."""
    import h5py
    import numpy as np
    with h5py.File(path, "r") as f:
        widths = tuple(int(x) for x in str(f.attrs["widths"]).split(","))
        u, v = np.asarray(f["classes.u"][()], np.float32), np.asarray(f["classes.v"][()], np.float32)
        sd = {k: torch.from_numpy(f[k][()]) for k in f.keys() if not k.startswith("classes.")}
        attrs = {k: (val.decode() if isinstance(val, bytes) else val) for k, val in f.attrs.items()}
    net = BlurNet(widths, len(u), len(v))
    net.load_state_dict_caffe(sd)
    return net, u, v, attrs


def rgb_to_input(rgb_uint8):
    """(N,H,W,3) uint8 RGB numpy/tensor -> (N,3,H,W) float BGR minus mean."""
    t = torch.as_tensor(rgb_uint8).float()
    t = t[..., [2, 1, 0]].permute(0, 3, 1, 2)
    return t - torch.tensor(MEAN_BGR).view(1, 3, 1, 1)


if __name__ == "__main__":
    import sys
    if "--check" in sys.argv:
        m = min_side()
        bad = [h for h in range(m, 4097) if not sizes(h)["crops_ok"]]
        print("min side", m, "invalid sides >= min:", bad[:10], len(bad))
        net = BlurNet((4, 4, 4, 4, 4), 3, 5)
        for h, w in [(m, m), (m + 1, m + 7), (45, 61), (70, 53), (97, 128)]:
            y = net(torch.zeros(1, 3, h, w))
            assert y.shape[2:] == (h, w), (y.shape, h, w)
        print("forward shapes ok")
        torch.manual_seed(0)
        for cin, cout, s, n in [(5, 3, 2, 7), (4, 6, 4, 5)]:
            ct = nn.ConvTranspose2d(cin, cout, 2 * s, stride=s, bias=False).double()
            x = torch.randn(2, cin, n, n + 2, dtype=torch.float64)
            d = (ct(x) - deconv_k2s(x, ct.weight, s)).abs().max().item()
            assert d < 1e-10, d
        net = BlurNet((8, 8, 16, 16, 16), 3, 5).double()
        for m in [net.score_pool2, net.score_pool3]:
            nn.init.normal_(m.weight, std=1.0)
        x = torch.randn(1, 3, 45, 61, dtype=torch.float64) * 50
        a = net(x)
        net.fast_deconv = False
        b = net(x)
        assert (a - b).abs().max().item() < 1e-9
        print("deconv_k2s == ConvTranspose2d ok")
        net.fast_deconv = True
        for h, w in [(45, 61), (32, 35)]:
            x = torch.randn(2, 3, h, w, dtype=torch.float64) * 50
            full = net(x)
            ph = [(py, px) for py in range(4) for px in range(4)]
            for (py, px), t in zip(ph, net.forward_phases(x, ph)):
                d = (full[..., py::4, px::4] - t).abs().max().item()
                assert d < 1e-9, (py, px, d)
        print("forward_phases == forward at every phase ok")
