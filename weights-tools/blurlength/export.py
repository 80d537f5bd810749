"""Exports a BlurLengthNet (or its checkpoint) to the shutterscope weight
scheme: model "blurlength", the net's variant ("v2", "v3", "v4"), the state dict's tensors under
their PyTorch names (BatchNorm counters dropped), the patch geometry and
length bins as attributes, so models/blurlength.cpp can check that it runs
the geometry the weights were trained for.

  /usr/bin/python3 weights-tools/blurlength/export.py CKPT.pt OUT.h5
"""
import hashlib
import os
import sys

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(HERE, ".."))
import h5_writer  # noqa: E402
import model as M  # noqa: E402
import patches as PT  # noqa: E402

CONVERTER_VERSION = "blurlength-export-1"

def tensors_of(net):
    """The state dict without BatchNorm counters, plus a zero bias for every
    conv that batch norm follows (trained bias-free): the engine's Conv2d
    reads a bias for every conv and folds the norm into it."""
    t = {}
    for k, v in net.state_dict().items():
        if k.endswith("num_batches_tracked"):
            continue
        t[k] = v.detach().cpu().float().numpy()
        if k.endswith(".conv.weight") and k.replace(".weight", ".bias") not in net.state_dict():
            t[k.replace(".weight", ".bias")] = np.zeros(v.shape[0], np.float32)
    return M.engine_tensors(net, t)


def export(net, out, meta):
    t = tensors_of(net)
    h = hashlib.sha256()
    for k in sorted(t):
        h.update(k.encode())
        h.update(t[k].tobytes())
    attrs = {"converter_version": CONVERTER_VERSION, "source_sha256": h.hexdigest(),
             "across": net.across, "along": PT.ALONG, "bin_step": PT.BIN_STEP, "l_max": PT.L_MAX,
             "norm_eps": PT.NORM_EPS, "bins": len(PT.BINS)}
    attrs.update(meta)
    h5_writer.write_weights(out, "blurlength", net.variant, attrs, t, compress=True)


def main():
    if len(sys.argv) != 3:
        sys.exit("usage: export.py CKPT.pt OUT.h5")
    st = torch.load(sys.argv[1], map_location="cpu")
    net = M.BlurLengthNet(st.get("args", {}).get("variant", "v2"))
    net.load_state_dict(st["model"])
    export(net, sys.argv[2], {"train_step": int(st["step"])})


if __name__ == "__main__":
    main()
