#!/usr/bin/env python3
"""convert.py IN OUT.h5 — checkpoint -> shutterscope HDF5 weight file.

IN may be
  * a RAFT checkpoint saved by torch.save, legacy or zip container, with the
    authors' names (princeton-vl/RAFT: fnet., cnet., update_block.) or
    torchvision's (feature_encoder., context_encoder., update_block.,
    mask_predictor.), with or without DataParallel's "module." prefix;
  * a .caffemodel (dispatched to blurnet/convert_caffe.py);
  * a project blur-net checkpoint (dispatched to blurnet/convert_ckpt.py).

RAFT files are written under the AUTHORS' names (our canonical names), with
the variant read from the key set and checked against the full manifest of
that variant (every name and shape). BatchNorm num_batches_tracked counters
are dropped (inference never reads them). Exit status 0 on success; on any
problem a one-line message and a non-zero status, and no OUT file.
"""
import collections
import hashlib
import importlib.util
import os
import re
import runpy
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import h5_writer  # noqa: E402
import torch_reader  # noqa: E402

CONVERTER_VERSION = "raft-convert 1"

RAFT_HPARAMS = {
    "small": dict(corr_levels=4, corr_radius=3, hidden_dim=96, context_dim=64, fnet_dim=128),
    "large": dict(corr_levels=4, corr_radius=4, hidden_dim=128, context_dim=128, fnet_dim=256),
}

BN_FIELDS = ("weight", "bias", "running_mean", "running_var")
BLURNET_CONVERTERS = {"caffe": "convert_caffe.py", "blurnet": "convert_ckpt.py"}


class ConvertError(Exception):
    """One-line reason the conversion was refused."""


# ---------------------------------------------------------------------------
# The authors' RAFT state dict, written out from their module tree
# (core/extractor.py, core/update.py, core/raft.py), in their registration
# order. This is the manifest a converted file must match exactly.
# ---------------------------------------------------------------------------

def _conv(out, name, cout, cin, kh, kw):
    out[name + ".weight"] = (cout, cin, kh, kw)
    out[name + ".bias"] = (cout,)


def _bn(out, name, c):
    for f in BN_FIELDS:
        out[name + "." + f] = (c,)


def _basic_encoder(out, p, out_dim, batch_norm):
    # BasicEncoder registers norm1 before conv1; instance norm has no parameters.
    if batch_norm:
        _bn(out, p + "norm1", 64)
    _conv(out, p + "conv1", 64, 3, 7, 7)
    cin = 64
    for li, (dim, stride) in enumerate(((64, 1), (96, 2), (128, 2)), start=1):
        for bi in range(2):
            s = stride if bi == 0 else 1
            b = "%slayer%d.%d." % (p, li, bi)
            _conv(out, b + "conv1", dim, cin, 3, 3)
            _conv(out, b + "conv2", dim, dim, 3, 3)
            if batch_norm:
                _bn(out, b + "norm1", dim)
                _bn(out, b + "norm2", dim)
                if s != 1:
                    _bn(out, b + "norm3", dim)
            if s != 1:
                # downsample = Sequential(conv, norm3): the same BN module is
                # registered twice, so the state dict holds it under both names.
                _conv(out, b + "downsample.0", dim, cin, 1, 1)
                if batch_norm:
                    _bn(out, b + "downsample.1", dim)
            cin = dim
    _conv(out, p + "conv2", out_dim, 128, 1, 1)


def _small_encoder(out, p, out_dim):
    # SmallEncoder: instance norm (fnet) or none (cnet), neither has parameters.
    _conv(out, p + "conv1", 32, 3, 7, 7)
    cin = 32
    for li, (dim, stride) in enumerate(((32, 1), (64, 2), (96, 2)), start=1):
        for bi in range(2):
            s = stride if bi == 0 else 1
            b = "%slayer%d.%d." % (p, li, bi)
            _conv(out, b + "conv1", dim // 4, cin, 1, 1)
            _conv(out, b + "conv2", dim // 4, dim // 4, 3, 3)
            _conv(out, b + "conv3", dim, dim // 4, 1, 1)
            if s != 1:
                _conv(out, b + "downsample.0", dim, cin, 1, 1)
            cin = dim
    _conv(out, p + "conv2", out_dim, 96, 1, 1)


def authors_raft_manifest(variant):
    """OrderedDict authors' name -> shape for 'small' or 'large'."""
    hp = RAFT_HPARAMS[variant]
    m = collections.OrderedDict()
    cor_planes = hp["corr_levels"] * (2 * hp["corr_radius"] + 1) ** 2
    hdim, cdim = hp["hidden_dim"], hp["context_dim"]
    if variant == "small":
        _small_encoder(m, "fnet.", hp["fnet_dim"])
        _small_encoder(m, "cnet.", hdim + cdim)
        u = "update_block."
        _conv(m, u + "encoder.convc1", 96, cor_planes, 1, 1)
        _conv(m, u + "encoder.convf1", 64, 2, 7, 7)
        _conv(m, u + "encoder.convf2", 32, 64, 3, 3)
        _conv(m, u + "encoder.conv", 80, 128, 3, 3)
        gin = hdim + 82 + cdim
        for g in "zrq":
            _conv(m, u + "gru.conv" + g, hdim, gin, 3, 3)
        _conv(m, u + "flow_head.conv1", 128, hdim, 3, 3)
        _conv(m, u + "flow_head.conv2", 2, 128, 3, 3)
    else:
        _basic_encoder(m, "fnet.", hp["fnet_dim"], batch_norm=False)
        _basic_encoder(m, "cnet.", hdim + cdim, batch_norm=True)
        u = "update_block."
        _conv(m, u + "encoder.convc1", 256, cor_planes, 1, 1)
        _conv(m, u + "encoder.convc2", 192, 256, 3, 3)
        _conv(m, u + "encoder.convf1", 128, 2, 7, 7)
        _conv(m, u + "encoder.convf2", 64, 128, 3, 3)
        _conv(m, u + "encoder.conv", 128 - 2, 64 + 192, 3, 3)
        gin = hdim + 128 + hdim
        for k, (kh, kw) in ((1, (1, 5)), (2, (5, 1))):
            for g in "zrq":
                _conv(m, "%sgru.conv%s%d" % (u, g, k), hdim, gin, kh, kw)
        _conv(m, u + "flow_head.conv1", 256, hdim, 3, 3)
        _conv(m, u + "flow_head.conv2", 2, 256, 3, 3)
        _conv(m, u + "mask.0", 256, hdim, 3, 3)
        _conv(m, u + "mask.2", 64 * 9, 256, 1, 1)
    return m


# ---------------------------------------------------------------------------
# torchvision -> authors: the reviewed name mapping. Each torchvision key must
# match exactly one rule; a rule may yield two names (the shared downsample
# BatchNorm). Checked against torchvision's module tree by tests/test_convert.cpp
# (via weights-tools/check_mapping.py) and, for raft_small, against the stored
# order of the official checkpoint.
# ---------------------------------------------------------------------------
_P = r"(weight|bias|running_mean|running_var)"
_ENCODER_RULES = [
    (r"convnormrelu\.0\." + _P, [r"conv1.\1"]),
    (r"convnormrelu\.1\." + _P, [r"norm1.\1"]),
    (r"conv\." + _P, [r"conv2.\1"]),
    (r"(layer\d\.\d)\.convnormrelu(\d)\.0\." + _P, [r"\1.conv\2.\3"]),
    (r"(layer\d\.\d)\.convnormrelu(\d)\.1\." + _P, [r"\1.norm\2.\3"]),
    (r"(layer\d\.\d)\.downsample\.0\." + _P, [r"\1.downsample.0.\2"]),
    # ResidualBlock's downsample BN is the authors' norm3, BottleneckBlock's norm4.
    (r"(layer\d\.\d)\.downsample\.1\." + _P, [r"\1.norm{DS}.\2", r"\1.downsample.1.\2"]),
]
_UPDATE_RULES = {
    "small": [
        (r"motion_encoder\.convcorr1\.0\." + _P, [r"encoder.convc1.\1"]),
        (r"motion_encoder\.convflow1\.0\." + _P, [r"encoder.convf1.\1"]),
        (r"motion_encoder\.convflow2\.0\." + _P, [r"encoder.convf2.\1"]),
        (r"motion_encoder\.conv\.0\." + _P, [r"encoder.conv.\1"]),
        (r"recurrent_block\.convgru1\.conv([zrq])\." + _P, [r"gru.conv\1.\2"]),
        (r"flow_head\.conv([12])\." + _P, [r"flow_head.conv\1.\2"]),
    ],
    "large": [
        (r"motion_encoder\.convcorr([12])\.0\." + _P, [r"encoder.convc\1.\2"]),
        (r"motion_encoder\.convflow([12])\.0\." + _P, [r"encoder.convf\1.\2"]),
        (r"motion_encoder\.conv\.0\." + _P, [r"encoder.conv.\1"]),
        (r"recurrent_block\.convgru([12])\.conv([zrq])\." + _P, [r"gru.conv\2\1.\3"]),
        (r"flow_head\.conv([12])\." + _P, [r"flow_head.conv\1.\2"]),
    ],
}
_MASK_RULES = [
    (r"convrelu\.0\." + _P, [r"mask.0.\1"]),
    (r"conv\." + _P, [r"mask.2.\1"]),
]


def _apply(rules, rest, ds_index=None):
    hits = []
    for pat, outs in rules:
        mt = re.fullmatch(pat, rest)
        if mt:
            hits.append([mt.expand(o.replace("{DS}", str(ds_index))) for o in outs])
    return hits


def torchvision_to_authors(name, variant):
    """Authors' name(s) for one torchvision key; raises ConvertError if no rule fits."""
    ds = 3 if variant == "large" else 4
    hits = []
    for tv, au in (("feature_encoder.", "fnet."), ("context_encoder.", "cnet.")):
        if name.startswith(tv):
            hits = [[au + n for n in h] for h in _apply(_ENCODER_RULES, name[len(tv):], ds)]
    if name.startswith("update_block."):
        hits = [["update_block." + n for n in h]
                for h in _apply(_UPDATE_RULES[variant], name[len("update_block."):])]
    if name.startswith("mask_predictor."):
        hits = [["update_block." + n for n in h] for h in _apply(_MASK_RULES, name[len("mask_predictor."):])]
    if len(hits) != 1:
        raise ConvertError("torchvision key %s matches %d mapping rules (expected 1)" % (name, len(hits)))
    return hits[0]


# ---------------------------------------------------------------------------

def sha256_of(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _strip_module(sd):
    out = collections.OrderedDict()
    for k, v in sd.items():
        k2 = k[len("module."):] if k.startswith("module.") else k
        if k2 in out:
            raise ConvertError("key %s appears both with and without the module. prefix" % k2)
        out[k2] = v
    return out


def detect_raft(sd):
    """('authors'|'torchvision', 'small'|'large') from the key set, or None."""
    keys = set(sd)
    if any(k.startswith("feature_encoder.") for k in keys):
        return "torchvision", ("large" if "mask_predictor.conv.weight" in keys else "small")
    if any(k.startswith("fnet.") for k in keys):
        return "authors", ("large" if "update_block.mask.0.weight" in keys else "small")
    return None


def _describe_mismatch(got, manifest):
    missing = [k for k in manifest if k not in got]
    extra = [k for k in got if k not in manifest]
    bad_shape = ["%s %s (expected %s)" % (k, tuple(got[k].shape), manifest[k])
                 for k in manifest if k in got and tuple(got[k].shape) != tuple(manifest[k])]
    parts = []
    if missing:
        parts.append("%d missing (%s%s)" % (len(missing), ", ".join(missing[:3]), ", ..." if len(missing) > 3 else ""))
    if extra:
        parts.append("%d unexpected (%s%s)" % (len(extra), ", ".join(extra[:3]), ", ..." if len(extra) > 3 else ""))
    if bad_shape:
        parts.append("%d with wrong shape (%s%s)" % (len(bad_shape), "; ".join(bad_shape[:2]),
                                                     "; ..." if len(bad_shape) > 2 else ""))
    return ", ".join(parts)


def raft_tensors(sd):
    """Canonical (authors'-named) tensors from a state dict of either naming.

    Returns (naming, variant, OrderedDict name -> float32 array) in the
    authors' order; raises ConvertError on an unknown or incomplete key set.
    """
    sd = _strip_module(sd)
    det = detect_raft(sd)
    if det is None:
        some = ", ".join(list(sd)[:3])
        raise ConvertError("unknown key set: not a RAFT state dict (first keys: %s)" % (some or "none"))
    naming, variant = det
    mapped = collections.OrderedDict()
    for k, v in sd.items():
        if k.endswith(".num_batches_tracked"):
            continue
        try:
            names = [k] if naming == "authors" else torchvision_to_authors(k, variant)
        except ConvertError:
            names = [k]  # no rule fits: reported below among the unexpected keys
        for n in names:
            if n in mapped:
                raise ConvertError("two source keys map to %s" % n)
            mapped[n] = v
    manifest = authors_raft_manifest(variant)
    problems = _describe_mismatch(mapped, manifest)
    if problems:
        raise ConvertError("unknown key set for RAFT-%s (%s names): %s" % (variant, naming, problems))
    out = collections.OrderedDict()
    for n in manifest:
        a = mapped[n]
        if a.dtype.kind != "f":
            raise ConvertError("tensor %s has dtype %s, expected floating point" % (n, a.dtype))
        a = a.astype(np.float32)
        bad = int(np.count_nonzero(~np.isfinite(a)))
        if bad:
            raise ConvertError("tensor %s has %d NaN/Inf values" % (n, bad))
        out[n] = a
    return naming, variant, out


def unique_param_count(tensors):
    """Parameters counted once: the downsample.1 duplicates of norm3/norm4 are the same tensor."""
    total = 0
    for n, a in tensors.items():
        if re.search(r"\.downsample\.1\.", n):
            continue
        total += a.size
    return total


def convert_raft(in_path, out_path, compress=False, extra_attrs=None):
    try:
        fmt, sd = torch_reader.read_checkpoint(in_path)
    except torch_reader.CheckpointError as e:
        raise ConvertError(str(e))
    naming, variant, tensors = raft_tensors(sd)
    attrs = dict(converter_version=CONVERTER_VERSION, source_sha256=sha256_of(in_path),
                 source_format="torch-" + fmt, source_naming=naming)
    attrs.update(RAFT_HPARAMS[variant])
    attrs.update(extra_attrs or {})
    try:
        h5_writer.write_weights(out_path, "raft", variant, attrs, tensors, compress=compress)
    except h5_writer.WriteError as e:
        raise ConvertError(str(e))
    return variant, naming, fmt, tensors


def _load_blurnet(script, in_path):
    path = os.path.join(HERE, "blurnet", script)
    if not os.path.exists(path):
        raise ConvertError("%s needs weights-tools/blurnet/%s, which is not in this checkout" % (in_path, script))
    spec = importlib.util.spec_from_file_location("ss_blurnet_" + script[:-3], path)
    mod = importlib.util.module_from_spec(spec)
    sys.path.insert(0, os.path.dirname(path))
    spec.loader.exec_module(mod)
    return path, mod


def _dispatch_blurnet(script, in_path, out_path):
    """Library use: convert(in, out) of the blur converter, its errors as ConvertError."""
    path, mod = _load_blurnet(script, in_path)
    if not hasattr(mod, "convert"):
        raise ConvertError("weights-tools/blurnet/%s has no convert(in_path, out_path)" % script)
    try:
        mod.convert(in_path, out_path)
    except Exception as e:  # the blur converters raise their own one-line error classes
        raise ConvertError(str(e).splitlines()[0] if str(e) else type(e).__name__)


def _run_blurnet_main(script, args):
    """Command-line use: hand every argument (and the exit status) to the blur converter."""
    path, mod = _load_blurnet(script, args[0])
    if hasattr(mod, "main"):
        return mod.main([path] + list(args)) or 0
    saved = sys.argv
    sys.argv = [path] + list(args)
    try:
        runpy.run_path(path, run_name="__main__")
    finally:
        sys.argv = saved
    return 0


def classify(in_path):
    """'caffe' | 'blurnet' | 'raft' for an existing file, None if it is no checkpoint at all."""
    if in_path.endswith(".caffemodel"):
        return "caffe"
    if torch_reader.detect_format(in_path) is None:
        return None
    return "raft" if _looks_like_raft(in_path) else "blurnet"


def _looks_like_raft(in_path):
    # Key names sit in the pickle as plain strings (zip members are stored
    # uncompressed), so this works even for a truncated file.
    with open(in_path, "rb") as f:
        data = f.read()
    return any(m in data for m in (b"fnet.conv1", b"feature_encoder.", b"cnet.conv1"))


def convert(in_path, out_path, compress=False):
    """Converts any supported input; returns a one-line report."""
    if not os.path.isfile(in_path):
        raise ConvertError("input not found: %s" % in_path)
    kind = classify(in_path)
    if kind is None:
        raise ConvertError("%s is not a torch checkpoint (neither zip nor legacy torch.save format) nor a .caffemodel"
                           % in_path)
    if kind != "raft":
        _dispatch_blurnet(BLURNET_CONVERTERS[kind], in_path, out_path)
        return "converted %s (%s) -> %s" % (in_path, kind, out_path)
    variant, naming, fmt, tensors = convert_raft(in_path, out_path, compress=compress)
    return ("wrote %s: raft-%s from %s-named %s checkpoint, %d tensors, %d parameters"
            % (out_path, variant, naming, fmt, len(tensors), unique_param_count(tensors)))


def main(argv):
    # Blur-net inputs go to their converter with every argument (e.g. --n-u for Caffe).
    first = next((a for a in argv[1:] if not a.startswith("--")), None)
    if first is not None and os.path.isfile(first):
        try:
            kind = classify(first)
            if kind in BLURNET_CONVERTERS:
                return _run_blurnet_main(BLURNET_CONVERTERS[kind], argv[1:])
        except ConvertError as e:
            print("convert.py: error: %s" % e, file=sys.stderr)
            return 1
    args = [a for a in argv[1:] if not a.startswith("--")]
    flags = [a for a in argv[1:] if a.startswith("--")]
    if len(args) != 2 or any(f not in ("--compress",) for f in flags):
        print("usage: convert.py IN OUT.h5 [--compress]", file=sys.stderr)
        return 2
    in_path, out_path = args
    try:
        print(convert(in_path, out_path, compress="--compress" in flags))
    except ConvertError as e:
        print("convert.py: error: %s" % e, file=sys.stderr)
        return 1
    except OSError as e:
        print("convert.py: error: %s: %s" % (e.filename or in_path, e.strerror), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
