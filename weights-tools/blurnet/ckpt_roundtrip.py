#!/usr/bin/env python3
"""ckpt_roundtrip.py OUT_DIR — test-time check of the train.py -> convert_ckpt.py -> C++ path.

Builds a small BlurNet exactly as train.py does (skip scales FOLDED into the
score_pool parameters), with seeded random weights, saves it in train.py's
checkpoint layout (OUT_DIR/ckpt_roundtrip.pt), converts it with
convert_ckpt.py (OUT_DIR/ckpt_roundtrip.h5) and writes the torch logits of a
seeded 57x66 image (OUT_DIR/ckpt_roundtrip_golden.h5: rgb, logits), which
the C++ test compares with its own forward pass over the converted file.
Needs torch; writes only under OUT_DIR (the build cache).
"""
import os
import sys

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.dirname(HERE))
import convert_ckpt  # noqa: E402
import h5_writer  # noqa: E402
import model as M  # noqa: E402


def main():
    out = sys.argv[1]
    os.makedirs(out, exist_ok=True)
    torch.set_num_threads(2)
    torch.manual_seed(11)
    widths, nu, nv = (8, 16, 16, 16, 24), 4, 5
    net = M.BlurNet(widths, nu, nv, fold_skip_scales=True).double()
    with torch.no_grad():
        for m in [net.score_fr, net.score_pool3, net.score_pool2]:
            m.weight.normal_(0, 1.0 / np.sqrt(m.weight.shape[1]))
            m.bias.normal_(0, 0.1)
        for m in [net.upscore2, net.upscore_pool3, net.upscore_pool2]:
            m.weight.add_(torch.randn_like(m.weight) * 0.1)
    u = np.arange(nu, dtype=np.float32)
    v = np.arange(nv, dtype=np.float32) - (nv - 1) / 2
    ck = os.path.join(out, "ckpt_roundtrip.pt")
    sd = {k: t.float() for k, t in net.state_dict().items()}
    torch.save({"model": sd, "config": {"widths": widths, "u_classes": u.tolist(), "v_classes": v.tolist()},
                "step": 0, "val": None}, ck)
    print(convert_ckpt.convert(ck, os.path.join(out, "ckpt_roundtrip.h5")))
    rng = np.random.default_rng(5)
    rgb = rng.integers(0, 256, size=(57, 66, 3), dtype=np.uint8)
    ref = M.BlurNet(widths, nu, nv, fold_skip_scales=True).double()
    ref.load_state_dict({k: t.double() for k, t in sd.items()})
    with torch.no_grad():
        lg = ref(M.rgb_to_input(rgb[None]).double())[0].float().numpy()
    h5_writer.write_h5(os.path.join(out, "ckpt_roundtrip_golden.h5"), {"generator": "ckpt_roundtrip.py"},
                       {"rgb": rgb, "logits": lg})


if __name__ == "__main__":
    main()
