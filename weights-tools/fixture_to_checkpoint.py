#!/usr/bin/env python3
"""fixture_to_checkpoint.py VARIANT OUTDIR [--fixtures tests/data]

Turns a committed RAFT fixture back into what the official files look like,
so raft_reference.py can be tested on it: OUTDIR/raft_VARIANT.pth is a
LEGACY-format torch.save of the weights under the authors' names with the
"module." prefix (as the authors' models.zip files are), in the authors'
order; OUTDIR/image{1,2}.png are the fixture's input images. The golden
file's `flow` is then what raft_reference.py must produce with --iters 4.
"""
import argparse
import collections
import os
import sys

import h5py
import numpy as np
import torch
from PIL import Image

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import convert  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("variant", choices=["small", "large"])
    ap.add_argument("outdir")
    ap.add_argument("--fixtures", default=os.path.join(os.path.dirname(HERE), "tests", "data"))
    a = ap.parse_args()
    os.makedirs(a.outdir, exist_ok=True)
    with h5py.File(os.path.join(a.fixtures, "raft_%s_random_weights.h5" % a.variant), "r") as f:
        stored = {k: f[k][()] for k in f.keys()}
    sd = collections.OrderedDict()
    for name in convert.authors_raft_manifest(a.variant):  # the authors' registration order
        sd["module." + name] = torch.from_numpy(np.ascontiguousarray(stored[name]))
    torch.save(sd, os.path.join(a.outdir, "raft_%s.pth" % a.variant), _use_new_zipfile_serialization=False)
    with h5py.File(os.path.join(a.fixtures, "raft_%s_random_golden.h5" % a.variant), "r") as g:
        for k in ("image1", "image2"):
            Image.fromarray(g[k][()]).save(os.path.join(a.outdir, k + ".png"))


if __name__ == "__main__":
    main()
