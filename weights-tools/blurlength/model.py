"""The blur-length model in PyTorch: the twin of models/blurlength.cpp.

Input (N, 1, 16, 64): a grey patch resampled along the flow direction
(patches.py), normalised per patch. Output (N, 41): logits over the length
bins 0, 0.5, ..., 20 px. Every convolution is 'valid' (no padding), so the
C++ engine can run many patches stacked in one tall image and read each
patch's answer from its own rows (models/blurlength.h explains the stride
trick for c3). The along axis keeps its full resolution up to c3 (sub-pixel
lengths), the across axis is halved at once and collapsed by c3.

  x  (N,1,16,64)
  c1 conv 3x3 /(2,1) -> (N,16,7,62)   BN ReLU
  c2 conv 3x3        -> (N,32,5,60)   BN ReLU
  c3 conv 5x3        -> (N,64,1,58)   BN ReLU   (the whole remaining height)
  c4 conv 1x3 /(1,2) -> (N,64,1,28)   BN ReLU
  c5 conv 1x3        -> (N,96,1,26)   BN ReLU
  c6 conv 1x3 /(1,2) -> (N,96,1,12)   BN ReLU
  fc1 conv 1x12      -> (N,128,1,1)   ReLU      (the whole along axis)
  fc2 conv 1x1       -> (N,41,1,1)    logits
"""
import numpy as np
import torch
import torch.nn as nn

import patches as PT

# (name, in, out, kernel, stride, batch norm)
LAYERS_V2 = [
    ("c1", 1, 16, (3, 3), (2, 1), True),
    ("c2", 16, 32, (3, 3), (1, 1), True),
    ("c3", 32, 64, (5, 3), (1, 1), True),
    ("c4", 64, 64, (1, 3), (1, 2), True),
    ("c5", 64, 96, (1, 3), (1, 1), True),
    ("c6", 96, 96, (1, 3), (1, 2), True),
    ("fc1", 96, 128, (1, 12), (1, 1), False),
    ("fc2", 128, len(PT.BINS), (1, 1), (1, 1), False),
]

# v3: a patch three times as wide across the flow (48 x 64), so that the
# net sees the texture's own sharpness across the flow over as much image as
# along it; the across axis is halved by c1..c3 and collapsed by c4.
#   x  (N,1,48,64)
#   c1 conv 3x3 /(2,1) -> (N,16,23,62)  BN ReLU
#   c2 conv 3x3 /(2,1) -> (N,32,11,60)  BN ReLU
#   c3 conv 3x3 /(2,1) -> (N,48,5,58)   BN ReLU
#   c4 conv 5x3        -> (N,64,1,56)   BN ReLU   (the whole remaining height)
#   c5 conv 1x3 /(1,2) -> (N,64,1,27)   BN ReLU
#   c6 conv 1x3        -> (N,96,1,25)   BN ReLU
#   c7 conv 1x3 /(1,2) -> (N,96,1,12)   BN ReLU
#   fc1 conv 1x12      -> (N,128,1,1)   ReLU
#   fc2 conv 1x1       -> (N,41,1,1)    logits
LAYERS_V3 = [
    ("c1", 1, 16, (3, 3), (2, 1), True),
    ("c2", 16, 32, (3, 3), (2, 1), True),
    ("c3", 32, 48, (3, 3), (2, 1), True),
    ("c4", 48, 64, (5, 3), (1, 1), True),
    ("c5", 64, 64, (1, 3), (1, 2), True),
    ("c6", 64, 96, (1, 3), (1, 1), True),
    ("c7", 96, 96, (1, 3), (1, 2), True),
    ("fc1", 96, 128, (1, 12), (1, 1), False),
    ("fc2", 128, len(PT.BINS), (1, 1), (1, 1), False),
]

# v4: v3's front end, one more layer along the flow (receptive field 27 px
# along, against v3's 19 at c7) and a translation-invariant head: fc1 reads
# the MEAN over the along positions of c8, so each of the 10 positions gives
# the same kind of local evidence and the head averages it, where v3's fc1
# weighs every position on its own. The engine runs that head as a plain
# 1x10 conv whose weights are fc1's 1x1 weights / 10 at every position
# (engine_tensors below), which is the same function.
#   ... c7 as v3                        -> (N,96,1,12)
#   c8 conv 1x3        -> (N,128,1,10)  BN ReLU
#   fc1 mean over 10, conv 1x1 -> (N,128,1,1)  ReLU  (engine: conv 1x10, tied)
#   fc2 conv 1x1       -> (N,41,1,1)    logits
LAYERS_V4 = LAYERS_V3[:7] + [
    ("c8", 96, 128, (1, 3), (1, 1), True),
    ("fc1", 128, 128, (1, 10), (1, 1), False),
    ("fc2", 128, len(PT.BINS), (1, 1), (1, 1), False),
]

# variant -> (layers, patch rows across the direction); along is PT.ALONG.
VARIANTS = {"v2": (LAYERS_V2, 16), "v3": (LAYERS_V3, 48), "v4": (LAYERS_V4, 48)}
# Layers that average their input over the along axis and apply a 1x1 conv
# (the table's kernel is the engine's equivalent tied conv).
POOLED = {"v4": {"fc1"}}


class Unit(nn.Module):
    def __init__(self, cin, cout, k, s, bn, relu):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, k, stride=s, bias=not bn)
        self.bn = nn.BatchNorm2d(cout) if bn else None
        self.relu = relu

    def forward(self, x):
        x = self.conv(x)
        if self.bn is not None:
            x = self.bn(x)
        return torch.relu(x) if self.relu else x


class PooledUnit(nn.Module):
    """Mean over the along axis, then a 1x1 conv (+ ReLU): the engine's
    1 x width conv with the same weights / width at every position."""

    def __init__(self, cin, cout, width, relu):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, (1, 1))
        self.width = width
        self.relu = relu

    def forward(self, x):
        assert x.shape[3] == self.width, "pooled layer expects %d along positions, got %d" % (self.width, x.shape[3])
        x = self.conv(x.mean(dim=3, keepdim=True))
        return torch.relu(x) if self.relu else x


class BlurLengthNet(nn.Module):
    def __init__(self, variant="v2"):
        super().__init__()
        self.variant = variant
        self.layers, self.across = VARIANTS[variant]
        pooled = POOLED.get(variant, set())
        for i, (name, cin, cout, k, s, bn) in enumerate(self.layers):
            relu = i + 1 < len(self.layers)
            if name in pooled:
                assert k[0] == 1 and s == (1, 1) and not bn
                setattr(self, name, PooledUnit(cin, cout, k[1], relu))
            else:
                setattr(self, name, Unit(cin, cout, k, s, bn, relu))

    def forward(self, x, blobs=None):
        for name, *_ in self.layers:
            x = getattr(self, name)(x)
            if blobs is not None:
                blobs[name] = x
        return x.flatten(1)  # (N, bins)


def engine_tensors(net, t):
    """t: the state dict as numpy arrays -> the engine's tensors: each pooled
    layer's 1x1 weight becomes the tied 1 x width conv (weight / width at
    every position)."""
    t = dict(t)
    for name in POOLED.get(net.variant, set()):
        w = t[name + ".conv.weight"]
        width = getattr(net, name).width
        t[name + ".conv.weight"] = np.ascontiguousarray(np.repeat(w, width, axis=3) / width, np.float32)
    return t


def from_engine_tensors(variant, t):
    """The inverse of engine_tensors: a tied 1 x width conv back to the 1x1
    weight (the sum over positions); positions that differ are refused."""
    t = dict(t)
    for name in POOLED.get(variant, set()):
        w = t[name + ".conv.weight"]
        if not np.allclose(w, w[..., :1], rtol=1e-6, atol=1e-8):
            raise ValueError("%s.conv.weight is not tied over the along positions" % name)
        t[name + ".conv.weight"] = np.ascontiguousarray(w.sum(axis=3, keepdims=True), np.float32)
    return t


def decode(logits):
    """-> expectation (N,), spread (N,) and confidence (N,): the probability
    mass within 1 px of the expectation."""
    return decode_probs(torch.softmax(logits.float(), 1))


def decode_probs(p):
    """decode() of length distributions p (N, bins) already normalised (e.g.
    an average of several patches' softmax)."""
    b = torch.as_tensor(PT.BINS, device=p.device)
    e = (p * b).sum(1)
    sd = torch.sqrt(torch.clamp((p * (b[None] - e[:, None]) ** 2).sum(1), min=0))
    conf = (p * ((b[None] - e[:, None]).abs() <= 1.0)).sum(1)
    return e, sd, conf
