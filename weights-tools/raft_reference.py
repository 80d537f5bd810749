#!/usr/bin/env python3
"""PyTorch reference flow for the official-weight tests.

raft_reference.py --checkpoint PTH --img1 A --img2 B [--iters 12] --out OUT.flo [--gt GT.flo]

Loads the checkpoint with the torch-free reader (authors' or torchvision
names, legacy or zip container), puts its tensors into torchvision's
raft_small / raft_large, pads the images as the authors' InputPadder does
("sintel" mode: replicate, split evenly, to a multiple of 8), runs the given
number of updates, unpads, writes Middlebury .flo atomically, and prints one
JSON line: variant, sizes, iterations, mean |flow|, seconds, and the end-point
error against --gt when given.

For raft_small the tensors go in by STORED ORDER (torchvision's key list and
the official checkpoint correspond position by position); the script also
checks that this equals the explicit name mapping of convert.py. raft_large
loads through the mapping (the authors' order differs: BatchNorms after
convs, shared downsample BatchNorms stored twice).
"""
import argparse
import json
import os
import sys
import time

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image
from torchvision.models.optical_flow import raft_large, raft_small

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import convert  # noqa: E402
import torch_reader  # noqa: E402

FLO_TAG = 202021.25


def read_flo(path):
    with open(path, "rb") as f:
        data = f.read()
    if len(data) < 12 or np.frombuffer(data[:4], "<f4")[0] != np.float32(FLO_TAG):
        raise SystemExit("raft_reference: error: %s is not a Middlebury .flo file" % path)
    w, h = (int(v) for v in np.frombuffer(data[4:12], "<i4"))
    if w <= 0 or h <= 0 or len(data) < 12 + 8 * w * h:
        raise SystemExit("raft_reference: error: %s is truncated or has a bad size" % path)
    uv = np.frombuffer(data[12:12 + 8 * w * h], "<f4").reshape(h, w, 2)
    return np.ascontiguousarray(uv.transpose(2, 0, 1))  # (2, h, w)


def write_flo(path, flow):
    """flow: (2, H, W) float32; written to path.tmp and renamed."""
    _, h, w = flow.shape
    tmp = path + ".tmp"
    try:
        with open(tmp, "wb") as f:
            f.write(np.array([FLO_TAG], "<f4").tobytes())
            f.write(np.array([w, h], "<i4").tobytes())
            f.write(np.ascontiguousarray(flow.transpose(1, 2, 0)).astype("<f4").tobytes())
        os.replace(tmp, path)
    except OSError as e:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise SystemExit("raft_reference: error: cannot write %s: %s" % (path, e.strerror))


def load_rgb(path):
    try:
        with Image.open(path) as im:
            return np.array(im.convert("RGB"), dtype=np.uint8)  # (H, W, 3), writable copy
    except (OSError, ValueError) as e:
        raise SystemExit("raft_reference: error: cannot read image %s: %s" % (path, str(e).splitlines()[0]))


def sintel_pad(h, w):
    pad_ht = (((h // 8) + 1) * 8 - h) % 8
    pad_wd = (((w // 8) + 1) * 8 - w) % 8
    return [pad_wd // 2, pad_wd - pad_wd // 2, pad_ht // 2, pad_ht - pad_ht // 2]


def build_model(ckpt_path):
    """torchvision RAFT holding the checkpoint's tensors; returns (model, variant, naming)."""
    try:
        _fmt, sd = torch_reader.read_checkpoint(ckpt_path)
        naming, variant, canon = convert.raft_tensors(sd)  # authors' names, manifest-checked
    except (torch_reader.CheckpointError, convert.ConvertError) as e:
        raise SystemExit("raft_reference: error: %s" % e)
    model, tv_keys, by_mapping = torchvision_model(variant, canon)
    new = {}
    if variant == "small":
        stored = [v for k, v in convert._strip_module(sd).items() if not k.endswith("num_batches_tracked")]
        if len(stored) != len(tv_keys):
            raise SystemExit("raft_reference: error: checkpoint has %d tensors, torchvision raft_small %d"
                             % (len(stored), len(tv_keys)))
        for k, v in zip(tv_keys, stored):
            if not np.array_equal(v.astype(np.float32), by_mapping[k]):
                raise SystemExit("raft_reference: error: stored order and name mapping disagree at %s" % k)
            new[k] = torch.from_numpy(v.astype(np.float32))
    else:
        new = {k: torch.from_numpy(v) for k, v in by_mapping.items()}
    load_state(model, new)
    return model, variant, naming


def torchvision_model(variant, canon):
    """An eval-mode torchvision raft_<variant>, its state-dict keys (without
    num_batches_tracked) and, for each, the tensor of `canon` (authors' names,
    as convert.py and the .h5 weight files hold them) the name mapping gives."""
    model = (raft_small if variant == "small" else raft_large)(weights=None)
    model.eval()
    tv_keys = [k for k in model.state_dict() if not k.endswith("num_batches_tracked")]
    by_mapping = {}
    for k in tv_keys:
        # A BatchNorm torch saves twice has two authors' names; a converted
        # file may hold either (convert.py keeps the last).
        names = convert.torchvision_to_authors(k, variant)
        hit = [n for n in reversed(names) if n in canon]
        if not hit:
            raise SystemExit("raft_reference: error: the weights lack %s (torchvision %s)" % (names[-1], k))
        by_mapping[k] = canon[hit[0]]
    return model, tv_keys, by_mapping


def load_state(model, new):
    missing, unexpected = model.load_state_dict(new, strict=False)
    if unexpected or any(not k.endswith("num_batches_tracked") for k in missing):
        raise SystemExit("raft_reference: error: state dict mismatch (missing %s, unexpected %s)"
                         % (missing[:3], unexpected[:3]))


def build_model_from_h5(h5_path):
    """torchvision RAFT holding a converted weight file's tensors (authors'
    names, model "raft"); returns (model, variant)."""
    import h5py
    with h5py.File(h5_path, "r") as f:
        if f.attrs.get("model") not in ("raft", b"raft"):
            raise SystemExit("raft_reference: error: %s is not a RAFT weight file" % h5_path)
        variant = f.attrs["variant"]
        variant = variant.decode() if isinstance(variant, bytes) else str(variant)
        canon = {k: f[k][()].astype(np.float32) for k in f.keys()}
    model, _keys, by_mapping = torchvision_model(variant, canon)
    load_state(model, {k: torch.from_numpy(v) for k, v in by_mapping.items()})
    return model, variant


def main():
    ap = argparse.ArgumentParser(description="PyTorch (torchvision) RAFT reference flow")
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--img1", required=True)
    ap.add_argument("--img2", required=True)
    ap.add_argument("--iters", type=int, default=12)
    ap.add_argument("--out", required=True)
    ap.add_argument("--gt", help="ground-truth .flo for the end-point error")
    args = ap.parse_args()
    if args.iters < 1:
        raise SystemExit("raft_reference: error: --iters must be >= 1")
    torch.set_num_threads(2)

    a, b = load_rgb(args.img1), load_rgb(args.img2)
    if a.shape != b.shape:
        raise SystemExit("raft_reference: error: images differ in size: %s vs %s" % (a.shape[:2], b.shape[:2]))
    h, w = a.shape[:2]
    pad = sintel_pad(h, w)
    if h + pad[2] + pad[3] < 128 or w + pad[0] + pad[1] < 128:
        # Below 128 px the 4th pyramid level is 1 px wide and RAFT's sampler divides by zero.
        raise SystemExit("raft_reference: error: images of %dx%d are too small for RAFT (padded size < 128)" % (w, h))
    model, variant, naming = build_model(args.checkpoint)

    def prep(img):
        t = torch.from_numpy(img).permute(2, 0, 1).float()[None]  # (1, 3, H, W), 0..255
        t = F.pad(t, pad, mode="replicate")  # authors pad before normalising; both commute exactly
        return 2 * (t / 255.0) - 1.0

    t0 = time.time()
    with torch.no_grad():
        flow_up = model(prep(a), prep(b), num_flow_updates=args.iters)[-1]  # (1, 2, Hp, Wp)
    seconds = time.time() - t0
    hp, wp = flow_up.shape[-2:]
    flow = flow_up[0, :, pad[2]:hp - pad[3], pad[0]:wp - pad[1]].numpy()  # (2, H, W)
    write_flo(args.out, flow)

    report = dict(checkpoint=os.path.basename(args.checkpoint), variant=variant, naming=naming, width=w, height=h,
                  pad=pad, iters=args.iters, mean_abs_flow=float(np.mean(np.hypot(flow[0], flow[1]))),
                  seconds=round(seconds, 3), torch_version=str(torch.__version__), out=args.out)
    if args.gt:
        gt = read_flo(args.gt)
        if gt.shape != flow.shape:
            raise SystemExit("raft_reference: error: ground truth is %dx%d, images %dx%d"
                             % (gt.shape[2], gt.shape[1], w, h))
        valid = np.isfinite(gt).all(axis=0) & (np.abs(gt).max(axis=0) < 1e9)
        epe = np.hypot(flow[0] - gt[0], flow[1] - gt[1])[valid]
        report["epe"] = float(epe.mean())
        report["epe_valid_pixels"] = int(valid.sum())
    print(json.dumps(report))


if __name__ == "__main__":
    main()
