#!/usr/bin/env python3
"""Checks convert.py's torchvision -> authors name mapping against torchvision's module tree.

check_mapping.py [OFFICIAL_RAFT_SMALL.pth]

For raft_small and raft_large built by torchvision (weights=None):
  * every state-dict key (but num_batches_tracked) maps by exactly one rule,
    onto names of the authors' manifest with the same shape, and the mapped
    names cover the manifest exactly once;
  * a Conv2d parameter maps onto an authors' conv, a BatchNorm2d entry onto an
    authors' norm (normN or the shared downsample.1);
  * the convolutions, taken in torchvision's registration order, map onto the
    authors' convolutions in THEIR registration order (this is what catches a
    swap between same-shaped modules, e.g. layer1.0 and layer1.1), and the same
    holds for the BatchNorms;
  * raft_small: the mapping equals the position-by-position correspondence of
    the two key lists, and, when the official checkpoint is given, the authors'
    manifest order equals its stored order.
Exit 0 with one summary line, or 1 with the first failure.
"""
import os
import re
import sys

import torch
from torchvision.models.optical_flow import raft_large, raft_small

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import convert  # noqa: E402
import torch_reader  # noqa: E402


def fail(msg):
    print("check_mapping: FAIL: " + msg, file=sys.stderr)
    sys.exit(1)


def module_of(name):
    return name.rsplit(".", 1)[0]


def is_authors_norm(module_name):
    return re.search(r"(^|\.)norm\d$", module_name) is not None or module_name.endswith(".downsample.1")


def check_variant(variant, factory):
    model = factory(weights=None)
    modules = dict(model.named_modules())
    sd = model.state_dict()
    manifest = convert.authors_raft_manifest(variant)
    produced = {}
    conv_seq, bn_seq = [], []
    for k, v in sd.items():
        if k.endswith("num_batches_tracked"):
            continue
        names = convert.torchvision_to_authors(k, variant)
        mod = modules[module_of(k)]
        for n in names:
            if n not in manifest:
                fail("%s -> %s, which is not an authors' RAFT-%s name" % (k, n, variant))
            if tuple(v.shape) != tuple(manifest[n]):
                fail("%s %s -> %s %s: shapes differ" % (k, tuple(v.shape), n, manifest[n]))
            if n in produced:
                fail("%s and %s both map to %s" % (produced[n], k, n))
            produced[n] = k
            if isinstance(mod, torch.nn.Conv2d) and is_authors_norm(module_of(n)):
                fail("conv parameter %s maps onto the norm %s" % (k, n))
            if isinstance(mod, torch.nn.BatchNorm2d) and not is_authors_norm(module_of(n)):
                fail("BatchNorm entry %s maps onto the non-norm %s" % (k, n))
        if k.endswith(".weight"):
            (conv_seq if isinstance(mod, torch.nn.Conv2d) else bn_seq).append(module_of(names[0]))
    missing = [n for n in manifest if n not in produced]
    if missing:
        fail("RAFT-%s names no torchvision key maps to: %s" % (variant, missing[:5]))
    authors_conv = [module_of(n) for n, s in manifest.items() if n.endswith(".weight") and len(s) == 4]
    authors_bn = []
    for n, s in manifest.items():
        m = module_of(n)
        # the shared BN appears as normK first, then again as downsample.1: count it once
        if n.endswith(".weight") and len(s) == 1 and not m.endswith(".downsample.1"):
            authors_bn.append(m)
    if conv_seq != authors_conv:
        i = next(i for i, (a, b) in enumerate(zip(conv_seq, authors_conv)) if a != b)
        fail("RAFT-%s conv order differs at #%d: torchvision gives %s, authors have %s"
             % (variant, i, conv_seq[i], authors_conv[i]))
    if bn_seq != authors_bn:
        fail("RAFT-%s BatchNorm order differs: %s vs %s" % (variant, bn_seq[:4], authors_bn[:4]))
    if variant == "small":
        tv_keys = [k for k in sd if not k.endswith("num_batches_tracked")]
        positional = dict(zip(tv_keys, manifest))
        for k in tv_keys:
            if convert.torchvision_to_authors(k, variant) != [positional[k]]:
                fail("raft_small: %s maps to %s by rule but %s by position"
                     % (k, convert.torchvision_to_authors(k, variant), positional[k]))
    return len([k for k in sd if not k.endswith("num_batches_tracked")]), len(manifest)


def main():
    torch.set_num_threads(2)
    s = check_variant("small", raft_small)
    l = check_variant("large", raft_large)
    official = ""
    if len(sys.argv) > 1:
        _fmt, sd = torch_reader.read_checkpoint(sys.argv[1])
        stored = [k[len("module."):] if k.startswith("module.") else k for k in sd]
        if stored != list(convert.authors_raft_manifest("small")):
            fail("official checkpoint's stored order differs from the authors' RAFT-small manifest")
        official = "; official raft-small stored order == manifest order (%d keys)" % len(stored)
    print("check_mapping: ok: raft_small %d -> %d names, raft_large %d -> %d names%s" % (s + l + (official,)))


if __name__ == "__main__":
    main()
