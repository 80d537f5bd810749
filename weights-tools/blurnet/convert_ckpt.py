#!/usr/bin/env python3
"""convert_ckpt.py CKPT.pt OUT.h5 [--n-u N]

A checkpoint written by train.py (best.pt or ckpt.pt) -> shutterscope HDF5
weights in the Caffe form the C++ net reads: the skip-scale folding used in
training is undone (score_pool3/2 weights divided by 0.01 / 0.0001), the
label tables become datasets classes.u / classes.v (px), and the widths,
training progress and validation metrics become attributes.

Tensors are read with weights-tools/torch_reader.py (no torch needed). The
class split and the training metadata come from the checkpoint's config when
torch is importable; without torch, --n-u (default 27, train.py's default
u = 0..26 px) splits the classes and the tables are train.py's 1 px grids.
"""
import hashlib
import json
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.dirname(HERE))

CONVERTER_VERSION = "blurnet-ckpt 1"
SKIP = {"score_pool3.weight": 0.01, "score_pool2.weight": 0.0001}


class ConvertError(Exception):
    """One-line reason the conversion was refused."""


def _meta(path):
    try:
        import torch
    except ImportError:
        return None
    ck = torch.load(path, map_location="cpu")
    return {"config": ck.get("config", {}), "step": ck.get("step"), "val": ck.get("val"),
            "samples": ck.get("samples")}


def convert(in_path, out_path, n_u=None):
    import h5_writer
    import torch_reader
    if not os.path.isfile(in_path):
        raise ConvertError("input not found: %s" % in_path)
    try:
        _, sd = torch_reader.read_checkpoint(in_path)
    except torch_reader.CheckpointError as e:
        raise ConvertError(str(e))
    sd = {k: np.asarray(v, np.float32) for k, v in sd.items() if k != "mean_bgr"}
    if "conv1.weight" not in sd or "score_fr.weight" not in sd:
        raise ConvertError("%s is not a blur-net checkpoint (no conv1/score_fr)" % in_path)
    meta = _meta(in_path)
    n = sd["score_fr.weight"].shape[0]
    if meta and meta["config"].get("u_classes"):
        u = np.asarray(meta["config"]["u_classes"], np.float32)
        v = np.asarray(meta["config"]["v_classes"], np.float32)
    else:
        nu = n_u or 27
        nv = n - nu
        u = np.arange(nu, dtype=np.float32)
        v = np.arange(nv, dtype=np.float32) - (nv - 1) / 2
    if len(u) + len(v) != n:
        raise ConvertError("label tables (%d + %d) do not match the %d classes" % (len(u), len(v), n))
    for k, s in SKIP.items():
        sd[k] = (sd[k].astype(np.float64) / s).astype(np.float32)
    widths = [int(sd["conv%d.weight" % i].shape[0]) for i in range(1, 6)]
    sd["classes.u"] = u
    sd["classes.v"] = v
    with open(in_path, "rb") as f:
        sha = hashlib.sha256(f.read()).hexdigest()
    attrs = {"converter_version": CONVERTER_VERSION, "source_sha256": sha,
             "widths": ",".join(map(str, widths)), "n_u": len(u), "n_v": len(v),
             "label_tables": "u = 0..%g px, v = %g..%g px, 1 px steps (project choice; Gong's are unpublished)"
                             % (u[-1], v[0], v[-1]),
             "trained_on": "synthetic blur rendered by weights-tools/blurnet/synth.py (bsds500-train, kodak24, "
                           "Debian sample photos)"}
    if meta:
        if meta["step"] is not None:
            attrs["train_step"] = int(meta["step"])
        if meta["val"]:
            attrs["val_metrics"] = json.dumps(meta["val"])
    variant = "project-slim" if widths == [32, 64, 128, 128, 256] else "project-" + "x".join(map(str, widths))
    try:
        h5_writer.write_weights(out_path, "blurnet", variant, attrs, sd)
    except h5_writer.WriteError as e:
        raise ConvertError(str(e))
    return "wrote %s: blurnet %s (widths %s, %d+%d classes%s)" % (
        out_path, variant, attrs["widths"], len(u), len(v),
        ", step %d" % attrs["train_step"] if "train_step" in attrs else "")


def main(argv):
    import argparse
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("input")
    ap.add_argument("output")
    ap.add_argument("--n-u", type=int)
    a = ap.parse_args(argv[1:])
    try:
        print(convert(a.input, a.output, a.n_u))
    except ConvertError as e:
        print("convert_ckpt.py: error: %s" % e, file=sys.stderr)
        return 1
    except OSError as e:
        print("convert_ckpt.py: error: %s: %s" % (e.filename or a.input, e.strerror), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
