#!/usr/bin/env python3
"""Compares a shutterscope audit trace (`--trace FILE.h5`) with PyTorch.

compare_trace.py TRACE.h5 [--weights W.h5] [--group G] [--rtol R] [--nmse N] [--all]

Reads the inputs and settings the trace records (the frames as the model
got them, iterations, the weight file and its sha256, which must match),
runs the PyTorch reference on them with forward hooks on the modules whose
names the trace uses, and prints one row per traced tensor in execution
order: index, name, shape, max |ours - torch|, NMSE (sum of squared
differences / sum of squared reference values), and the verdict. A tensor
diverges when

    max |d| > rtol * max(1, max |torch|)   or   NMSE > nmse

(defaults below, set from measured traces; docs/ARCHITECTURE.md, "Audit
trace"). The last line names the first diverging tensor, or says all agree.

RAFT (trace attribute model raft-small / raft-large): torchvision's RAFT
with the weight file's tensors (raft_reference.py), run step by step with
the authors' semantics (make_raft_fixtures.run_steps, whose names the
golden tests and the trace share: fmap1, net0, iter{k}_corr, ...), plus a
hook per module for the layer-level names (torchvision module names mapped
to the authors' by convert.torchvision_to_authors). Where our kernel fused
an activation into a conv that torch applies outside the module, the trace
says which (dataset attribute `activation`) and it is applied to torch's
module output before comparing.

The blur-length model (model blurlength-v2 / -v3; `blur --direction/--along
--trace`, or estimate's pair{i}/blur group): model.py's BlurLengthNet on
each traced batch's input patches, every layer and the softmax length
distribution.

Exit status: 0 every compared tensor agrees; 1 one diverges; 2 usage or a
trace this script cannot read; 3 a missing file; 4 the weight file is not
the one the trace was made with.
"""
import argparse
import os
import sys

import h5py
import numpy as np
import torch
import torch.nn.functional as F

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import convert  # noqa: E402
import make_raft_fixtures  # noqa: E402
import raft_reference  # noqa: E402

# Measured (docs/ARCHITECTURE.md, "Audit trace"): official RAFT-small,
# AVX-512 kernels, FlyingChairs 11439 / Sintel 16->17: the worst
# max |d| / max(1, max|torch|) 1.9e-4 / 2.7e-4 (the GRU's tanh gate, late
# iterations), the worst NMSE 1.3e-8 / 2.1e-7 (the last iterations'
# delta_flow, whose values are close to zero). The bounds leave 7x and 47x
# of margin; a real fault (a wrong weight, a lost ReLU, one value off by
# 0.5) is orders of magnitude above them.
DEFAULT_RTOL = 2e-3
DEFAULT_NMSE = 1e-5


def die(msg, code):
    print("compare_trace: error: %s" % msg, file=sys.stderr)
    sys.exit(code)


def text(v):
    return v.decode() if isinstance(v, bytes) else str(v)


ACTIVATIONS = {"none": lambda t: t, "relu": F.relu, "sigmoid": torch.sigmoid, "tanh": torch.tanh}


# ---------------------------------------------------------------------------
# RAFT

def raft_module_names(model, variant):
    """torchvision module name -> (trace name, kind): kind 'batch' for the
    feature encoder (run on both images: [0], [1]), 'iter' for modules run
    once per update (iter{k}_), 'once' otherwise."""
    from torchvision.ops.misc import Conv2dNormActivation
    from torchvision.models.optical_flow.raft import BottleneckBlock, ResidualBlock
    keys = set(model.state_dict())
    mods = dict(model.named_modules())
    out = {}
    for name, m in mods.items():
        parent = mods.get(name.rsplit(".", 1)[0]) if "." in name else None
        if isinstance(m, Conv2dNormActivation):
            key = name + ".0.weight"
        elif isinstance(m, torch.nn.Conv2d) and not isinstance(parent, Conv2dNormActivation):
            key = name + ".weight"
        elif isinstance(m, (ResidualBlock, BottleneckBlock)):
            key = None
        elif name == "update_block.motion_encoder":
            out[name] = ("update_block.encoder", "iter")
            continue
        else:
            continue
        if key is None:  # a block: its prefix, mapped as the encoders are
            au = name.replace("feature_encoder.", "fnet.", 1).replace("context_encoder.", "cnet.", 1)
        else:
            if key not in keys:
                continue
            au = convert.torchvision_to_authors(key, variant)[0][:-len(".weight")]
        kind = ("batch" if name.startswith("feature_encoder.") else
                "iter" if name.startswith(("update_block.", "mask_predictor.")) else "once")
        out[name] = (au, kind)
    return out


def raft_reference_tensors(trace, group, weights):
    """Every tensor the PyTorch reference computes, by trace name."""
    model, variant = raft_reference.build_model_from_h5(weights)
    if "raft-" + variant != text(trace.attrs["model"]):
        die("the trace is of %s, the weights are RAFT-%s" % (text(trace.attrs["model"]), variant), 4)
    g = trace[group] if group else trace
    img1, img2 = g["image1"][()], g["image2"][()]  # (H, W, 3) uint8
    iters = int(trace.attrs["iters"])
    h, w = img1.shape[:2]
    pad = make_raft_fixtures.sintel_pad(h, w)
    p1 = F.pad(make_raft_fixtures.normalise(img1), pad, mode="replicate")  # (1, 3, Hp, Wp)
    p2 = F.pad(make_raft_fixtures.normalise(img2), pad, mode="replicate")
    rec = {"image1_normalised": p1[0], "image2_normalised": p2[0]}
    calls = {}

    def hook_for(tv_name, au, kind):
        def hook(_mod, _inp, out):
            out = out.detach().clone()
            if kind == "batch":
                for b in range(out.shape[0]):
                    rec["%s[%d]" % (au, b)] = out[b]
            elif kind == "iter":
                k = calls.get(tv_name, 0)
                calls[tv_name] = k + 1
                rec["iter%d_%s" % (k, au)] = out[0]
            else:
                rec[au] = out[0]
        return hook

    handles = [model.get_submodule(n).register_forward_hook(hook_for(n, au, kind))
               for n, (au, kind) in raft_module_names(model, variant).items()]
    with torch.no_grad():
        ups = make_raft_fixtures.run_steps(model, p1, p2, iters, rec=rec, check_lookup=False)
    for hd in handles:
        hd.remove()
    rec["flow"] = make_raft_fixtures.unpad(ups[-1], pad)[0]
    return rec


# ---------------------------------------------------------------------------
# The blur-length model

def blurlength_reference_tensors(trace, group, weights):
    """model.py's BlurLengthNet on each traced batch's input patches (the
    engine's own resampled, normalised patches: the resampling has its own
    golden test), every layer as (n*C, h, w) and the softmax distribution."""
    sys.path.insert(0, os.path.join(HERE, "blurlength"))
    import make_fixtures as blur_fixtures  # noqa: E402  (weights-tools/blurlength)
    net = blur_fixtures.load_net(weights)
    g = trace[group] if group else trace
    rec = {}
    b = 0
    while "batch%d_input" % b in g:
        x = torch.from_numpy(g["batch%d_input" % b][()])  # (n, across, 64)
        blobs = {}
        with torch.no_grad():
            logits = net(x[:, None], blobs)  # (n, bins)
        for name, t in blobs.items():
            n, c, h, w = t.shape
            rec["batch%d_%s" % (b, name)] = t.reshape(n * c, h, w)
        rec["batch%d_distribution" % b] = torch.softmax(logits.double(), 1)[None]  # (1, n, bins)
        b += 1
    return rec


# ---------------------------------------------------------------------------

def compare(trace, group, ref, rtol, nmse_tol):
    g = trace[group] if group else trace
    rows = []
    for name, d in g.items():
        if not isinstance(d, h5py.Dataset) or "index" not in d.attrs:
            continue  # the input frames, other groups
        rows.append((int(d.attrs["index"]), name, d))
    rows.sort()
    results = []
    for idx, name, d in rows:
        ours = d[()].astype(np.float64)
        if name not in ref:
            results.append((idx, name, ours.shape, None, None, None, "no reference"))
            continue
        act = ACTIVATIONS.get(text(d.attrs.get("activation", "none")))
        if act is None:
            die("%s has activation %s, which this script does not know" % (name, text(d.attrs["activation"])), 2)
        theirs = act(ref[name].float()).numpy().astype(np.float64)
        if theirs.ndim == 2:
            theirs = theirs[None]
        if theirs.shape != ours.shape:
            results.append((idx, name, ours.shape, np.inf, np.inf, np.inf, "DIVERGES (torch shape %s)" % (theirs.shape,)))
            continue
        diff = np.abs(ours - theirs)
        max_abs = float(np.max(diff)) if diff.size else 0.0
        if not np.all(np.isfinite(ours)):
            max_abs = np.inf
        den = float(np.sum(theirs * theirs))
        nmse = float(np.sum(diff * diff)) / den if den > 0 else (0.0 if max_abs == 0 else np.inf)
        rel = max_abs / max(1.0, float(np.max(np.abs(theirs))) if theirs.size else 1.0)
        ok = rel <= rtol and nmse <= nmse_tol
        results.append((idx, name, ours.shape, max_abs, nmse, rel, "ok" if ok else "DIVERGES"))
    return results


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("trace")
    ap.add_argument("--weights", help="the weight file (default: the path the trace records)")
    ap.add_argument("--group", default="", help="the trace group to compare (estimate: pair0, pair1, ...)")
    ap.add_argument("--rtol", type=float, default=DEFAULT_RTOL, help="max |d| bound, relative to max(1, max|torch|)")
    ap.add_argument("--nmse", type=float, default=DEFAULT_NMSE, help="bound on the normalised mean squared error")
    ap.add_argument("--quiet", action="store_true", help="print only diverging rows and the verdict")
    args = ap.parse_args()
    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "2")))
    if not os.path.exists(args.trace):
        die("no such trace: %s" % args.trace, 3)
    try:
        trace = h5py.File(args.trace, "r")
    except OSError as e:
        die("%s is not an HDF5 file (%s)" % (args.trace, e), 2)
    with trace:
        if text(trace.attrs.get("format", "")) != "shutterscope-trace":
            die("%s is not a shutterscope trace (no format attribute)" % args.trace, 2)
        group = args.group.strip("/")
        if group and group not in trace:
            die("the trace has no group %s (it has: %s)" % (group, ", ".join(
                k for k in trace if isinstance(trace[k], h5py.Group)) or "none"), 2)
        # estimate puts the blur model's tensors under pair{i}/blur, with its
        # own blur_model / blur_weights / blur_weights_sha256 attributes.
        role = "blur_" if group.split("/")[-1] == "blur" else ""
        model = text(trace.attrs.get(role + "model", ""))
        weights = args.weights or text(trace.attrs.get(role + "weights", ""))
        if not os.path.exists(weights):
            die("weight file %s not found (pass --weights)" % weights, 3)
        want = text(trace.attrs.get(role + "weights_sha256", ""))
        got = convert.sha256_of(weights)
        if got != want:
            die("%s has sha256 %s, the trace was made with %s" % (weights, got, want), 4)
        if model.startswith("raft-"):
            ref = raft_reference_tensors(trace, group, weights)
        elif model.startswith("blurlength-"):
            ref = blurlength_reference_tensors(trace, group, weights)
        else:
            die("the trace's model %r has no reference here" % model, 2)
        results = compare(trace, group, ref, args.rtol, args.nmse)

    compared = [r for r in results if r[3] is not None]
    if not compared:
        die("no traced tensor has a reference counterpart", 2)
    print("%5s  %-46s %-18s %12s %12s  %s" % ("index", "tensor", "shape", "max|d|", "NMSE", "verdict"))
    for idx, name, shape, max_abs, nmse, _rel, verdict in results:
        if args.quiet and verdict == "ok":
            continue
        shp = "x".join(str(s) for s in shape)
        if max_abs is None:
            print("%5d  %-46s %-18s %12s %12s  %s" % (idx, name, shp, "-", "-", verdict))
        else:
            print("%5d  %-46s %-18s %12.3e %12.3e  %s" % (idx, name, shp, max_abs, nmse, verdict))
    bad = [r for r in results if r[6].startswith("DIVERGES")]
    unmatched = len(results) - len(compared)
    print("compared %d tensors (%d without a reference) against PyTorch, rtol %g, NMSE %g"
          % (len(compared), unmatched, args.rtol, args.nmse))
    if bad:
        print("first divergence: %s (index %d, max|d| %.3e, NMSE %.3e); %d tensors diverge"
              % (bad[0][1], bad[0][0], bad[0][3], bad[0][4], len(bad)))
        sys.exit(1)
    worst = max(compared, key=lambda r: r[4])
    worst_rel = max(compared, key=lambda r: r[5])
    print("all %d compared tensors agree (worst NMSE %.3e: %s; worst max|d| / max(1, max|torch|) %.3e: %s)"
          % (len(compared), worst[4], worst[1], worst_rel[5], worst_rel[1]))


if __name__ == "__main__":
    main()
