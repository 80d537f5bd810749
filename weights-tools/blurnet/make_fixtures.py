#!/usr/bin/env python3
"""Builds the blur-net test fixtures from SEEDED RANDOM weights (nothing here
comes from ../shared or from trained weights):

  tests/data/blurnet_random_weights.h5   shutterscope weight file, widths 8,16,24,24,32, 5+7 classes
  tests/data/blurnet_golden.h5           inputs a (45x61) and b (70x53) as uint8 RGB; for each the
                                         PyTorch (float64) logits, both decodes (labels.decode), and
                                         for `a` every intermediate blob by its Caffe name
  tests/data/blurnet_random_v2.caffemodel  the same weights as a V2 NetParameter (`layer`, BlobShape,
                                         packed floats, Scale layers carrying 0.01 / 0.0001 blobs)
  tests/data/blurnet_random_v1.caffemodel  the same as a legacy V1 NetParameter (`layers`, enum
                                         types, legacy num/channels/height/width, unpacked floats)

The caffemodels are written with python3-protobuf from caffe_subset.proto
(Caffe's field numbers), compiled with protoc at run time, so the reader in
convert_caffe.py is checked against an independent encoder.

Usage: /usr/bin/python3 weights-tools/blurnet/make_fixtures.py [OUT_DIR]
"""
import hashlib
import importlib
import os
import subprocess
import sys
import tempfile

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.dirname(HERE))
import h5_writer  # noqa: E402
import labels  # noqa: E402
import model as M  # noqa: E402

WIDTHS = (8, 16, 24, 24, 32)
U_CLS = np.arange(0, 5, dtype=np.float32)          # 0..4 px
V_CLS = np.arange(-3, 4, dtype=np.float32)         # -3..3 px
SIZES = {"a": (45, 61), "b": (70, 53)}
SEED = 20240317


def random_net():
    torch.manual_seed(SEED)
    net = M.BlurNet(WIDTHS, len(U_CLS), len(V_CLS), fold_skip_scales=False).double()
    with torch.no_grad():
        for m in [net.conv1, net.conv2, net.conv3, net.conv4, net.conv5, net.score_fr, net.score_pool3,
                  net.score_pool2]:
            m.bias.normal_(0, 0.1)
        for m in [net.score_fr, net.score_pool3, net.score_pool2]:
            m.weight.normal_(0, 1.0 / np.sqrt(m.weight.shape[1]))
        for m in [net.upscore2, net.upscore_pool3, net.upscore_pool2]:
            m.weight.add_(torch.randn_like(m.weight) * 0.1)
    return net


def test_image(h, w, seed):
    """Smooth structure + edges + noise so every layer sees varied input."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    img = np.zeros((h, w, 3))
    for c in range(3):
        fx, fy, ph = rng.uniform(0.05, 0.4, 2).tolist() + [rng.uniform(0, 6)]
        img[:, :, c] = 128 + 80 * np.sin(fx * xx + ph) * np.cos(fy * yy)
    img[(xx - w / 2) ** 2 + (yy - h / 2) ** 2 < (min(h, w) / 4) ** 2] += 40
    img += rng.normal(0, 12, img.shape)
    return np.clip(img, 0, 255).round().astype(np.uint8)


def calibrate_skips(net, x):
    """Random score_pool weights under Caffe's 0.01 / 0.0001 factors would make
    the skip branches invisible in the logits; scale them so each crop is about
    as large as the upsampled scores it is added to, so the test sees them."""
    with torch.no_grad():
        _, b = net(x, return_blobs=True)
        net.score_pool3.weight.mul_(float(b["upscore2"].std() / b["score_pool3c"].std()))
        _, b = net(x, return_blobs=True)
        net.score_pool2.weight.mul_(float(b["upscore_pool3"].std() / b["score_pool2c"].std()))


def caffe_module(tmp):
    subprocess.check_call(["protoc", "--proto_path=" + HERE, "--python_out=" + tmp,
                           os.path.join(HERE, "caffe_subset.proto")])
    sys.path.insert(0, tmp)
    return importlib.import_module("caffe_subset_pb2")


def write_caffemodels(net, out_dir):
    sd = net.state_dict_caffe()
    with tempfile.TemporaryDirectory() as tmp:
        pb = caffe_module(tmp)
        order = ["conv1", "conv2", "conv3", "conv4", "conv5", "score_fr", "upscore2", "score_pool3",
                 "upscore_pool3", "score_pool2", "upscore_pool2"]
        ks = {"conv1": (7, 30), "conv2": (5, 0), "conv3": (3, 0), "conv4": (3, 0), "conv5": (3, 0)}

        # V2: `layer`, string types, BlobShape, packed floats, non-weight layers in between.
        net2 = pb.NetParameter(name="blurnet-fixture")
        net2.input.append("data")
        net2.layer.add(name="data", type="Input", top=["data"])
        for name in order:
            L = net2.layer.add(name=name, type="Deconvolution" if name.startswith("upscore") else "Convolution")
            w = sd[name + ".weight"].numpy()
            k, pad = ks.get(name, (w.shape[2], 0))
            cp = L.convolution_param
            cp.num_output = w.shape[1] if name.startswith("upscore") else w.shape[0]
            cp.kernel_size.append(k)
            if pad:
                cp.pad.append(pad)
            blobs = [w] + ([sd[name + ".bias"].numpy()] if name + ".bias" in sd else [])
            if name.startswith("upscore"):
                cp.bias_term = False
                cp.stride.append(4 if name == "upscore_pool2" else 2)
            for arr in blobs:
                B = L.blobs.add()
                B.shape.dim.extend(arr.shape)
                B.data.extend(arr.astype(np.float32).reshape(-1).tolist())
            if name.startswith("conv"):
                net2.layer.add(name="relu" + name[4:], type="ReLU", bottom=[name], top=[name])
                net2.layer.add(name="pool" + name[4:], type="Pooling", bottom=[name], top=["pool" + name[4:]])
        for name, s in [("scale_pool3", 0.01), ("scale_pool2", 0.0001)]:
            L = net2.layer.add(name=name, type="Scale")
            B = L.blobs.add()
            B.shape.dim.append(1)
            B.data.append(s)
        net2.layer.add(name="score", type="Crop")
        p2 = os.path.join(out_dir, "blurnet_random_v2.caffemodel")
        with open(p2, "wb") as f:
            f.write(net2.SerializeToString())

        # V1: legacy `layers`, enum types, legacy 4-D dims, unpacked floats.
        V1 = pb.V1LayerParameter
        net1 = pb.NetParameter(name="blurnet-fixture-v1")
        for name in order:
            L = net1.layers.add(name=name, type=V1.DECONVOLUTION if name.startswith("upscore") else V1.CONVOLUTION)
            w = sd[name + ".weight"].numpy()
            blobs = [w] + ([sd[name + ".bias"].numpy()] if name + ".bias" in sd else [])
            for arr in blobs:
                B = L.blobs.add()
                d = (1, 1, 1, arr.shape[0]) if arr.ndim == 1 else arr.shape
                B.num, B.channels, B.height, B.width = [int(x) for x in d]
                B.data.extend(arr.astype(np.float32).reshape(-1).tolist())
            net1.layers.add(name="relu_" + name, type=V1.RELU)
        p1 = os.path.join(out_dir, "blurnet_random_v1.caffemodel")
        with open(p1, "wb") as f:
            f.write(net1.SerializeToString())
    return p2, p1


def main():
    out_dir = sys.argv[1] if len(sys.argv) > 1 else os.path.join(HERE, "..", "..", "tests", "data")
    os.makedirs(out_dir, exist_ok=True)
    torch.set_num_threads(2)
    net = random_net()
    imgs = {k: test_image(h, w, i + 1) for i, (k, (h, w)) in enumerate(SIZES.items())}
    calibrate_skips(net, M.rgb_to_input(imgs["a"][None]).double())

    sd = net.state_dict_caffe()
    tensors = {k: v.numpy().astype(np.float32) for k, v in sd.items()}
    tensors["classes.u"] = U_CLS
    tensors["classes.v"] = V_CLS
    blob = b"".join(tensors[k].tobytes() for k in sorted(tensors))
    attrs = {"converter_version": "blurnet-fixture 1",
             "source_sha256": hashlib.sha256(blob).hexdigest(),
             "widths": ",".join(map(str, WIDTHS)), "seed": SEED,
             "n_u": len(U_CLS), "n_v": len(V_CLS)}
    wpath = os.path.join(out_dir, "blurnet_random_weights.h5")
    h5_writer.write_weights(wpath, "blurnet", "fixture-random", attrs, tensors)

    # The reference runs in float64 on exactly the float32 weights the file holds.
    ref = M.BlurNet(WIDTHS, len(U_CLS), len(V_CLS), fold_skip_scales=False).double()
    ref.load_state_dict_caffe({k: torch.from_numpy(tensors[k]).double() for k in sd})
    ds = {}
    for k, rgb in imgs.items():
        x = M.rgb_to_input(rgb[None]).double()
        with torch.no_grad():
            logits, blobs = ref(x, return_blobs=True)
        ds[k + ".rgb"] = rgb
        ds[k + ".logits"] = logits[0].float().numpy()
        for mode in ["argmax", "subpixel"]:
            K, conf = labels.decode(logits, U_CLS, V_CLS, mode)
            ds[k + ".blur_" + mode] = K[0].numpy()
            ds[k + ".conf_" + mode] = conf[0].numpy()
        if k == "a":
            for name, t in blobs.items():
                if name != "score":
                    ds[k + "." + name] = t[0].float().numpy()
    h5_writer.write_h5(os.path.join(out_dir, "blurnet_golden.h5"),
                       {"widths": attrs["widths"], "seed": SEED, "generator": "make_fixtures.py"}, ds, compress=True)
    p2, p1 = write_caffemodels(ref, out_dir)
    for p in [wpath, os.path.join(out_dir, "blurnet_golden.h5"), p2, p1]:
        print("wrote %s (%d bytes)" % (p, os.path.getsize(p)))


if __name__ == "__main__":
    main()
