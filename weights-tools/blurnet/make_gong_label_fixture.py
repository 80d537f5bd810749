#!/usr/bin/env python3
"""make_gong_label_fixture.py OUT.caffemodel U V [--n-u N] [--n-v N]

Writes a tiny V2 caffemodel of the blur classifier's deploy layout whose
every output pixel names ONE class pair, chosen by its labels in Gong et
al.'s convention (donggong1/motion-flow-syn, `script_data_gen.m` with
q_type 'uv_half'): u in 0..n_u-1 px, v in -(n_v-1)/2..(n_v-1)/2 px, where
label (u, v) is the blur that Gong's renderer draws for that pair. Used by
tests/test_blur_net.cpp (BlurNet.GongLabelsKeepTheirDirection) to check that
convert_caffe.py + the C++ decoder read such a net's v the way Gong's
renderer drew it.

How the net answers one class everywhere: every convolution and skip score
is zero, so score_fr is its bias everywhere; the bias is +30 on the channel
of u = U and on the channel of v = V, 0 elsewhere; the three deconvolutions
are per-class sums (diagonal, all ones), which multiply that constant by a
positive count, so the argmax is (U, V) at every pixel.

The file is encoded by python3-protobuf from a message description built
here with Caffe's field numbers (NetParameter.layer = 100,
LayerParameter.name/type/blobs = 1/2/7, BlobProto.shape/data = 7/5,
BlobShape.dim = 1): no protoc needed, and not the converter's own reader.
"""
import argparse
import sys

import numpy as np
from google.protobuf import descriptor_pb2, message_factory

WIDTHS = (4, 4, 4, 4, 4)
KERNELS = {"conv1": 7, "conv2": 5, "conv3": 3, "conv4": 3, "conv5": 3}
DECONV = {"upscore2": 4, "upscore_pool3": 4, "upscore_pool2": 8}
LOGIT = 30.0


def caffe_messages():
    F = descriptor_pb2.FieldDescriptorProto
    fd = descriptor_pb2.FileDescriptorProto(name="gong_fixture_caffe.proto", package="gongfix", syntax="proto2")

    def add(msg_name, fields):
        m = fd.message_type.add(name=msg_name)
        for name, number, typ, repeated, type_name, packed in fields:
            f = m.field.add(name=name, number=number, type=typ,
                            label=F.LABEL_REPEATED if repeated else F.LABEL_OPTIONAL)
            if type_name:
                f.type_name = ".gongfix." + type_name
            if packed:
                f.options.packed = True

    add("BlobShape", [("dim", 1, F.TYPE_INT64, True, None, True)])
    add("BlobProto", [("shape", 7, F.TYPE_MESSAGE, False, "BlobShape", False),
                      ("data", 5, F.TYPE_FLOAT, True, None, True)])
    add("LayerParameter", [("name", 1, F.TYPE_STRING, False, None, False),
                           ("type", 2, F.TYPE_STRING, False, None, False),
                           ("blobs", 7, F.TYPE_MESSAGE, True, "BlobProto", False)])
    add("NetParameter", [("name", 1, F.TYPE_STRING, False, None, False),
                         ("layer", 100, F.TYPE_MESSAGE, True, "LayerParameter", False)])
    return message_factory.GetMessages([fd])


def tensors(n_u, n_v, u, v):
    n = n_u + n_v
    u_tab = np.arange(n_u, dtype=np.float64)
    v_tab = np.arange(n_v, dtype=np.float64) - (n_v - 1) / 2
    if u not in u_tab or v not in v_tab:
        raise SystemExit("make_gong_label_fixture.py: error: (%g, %g) is not a class of u 0..%d, v %g..%g"
                         % (u, v, n_u - 1, v_tab[0], v_tab[-1]))
    t, cin = {}, 3
    for name, c in zip(["conv1", "conv2", "conv3", "conv4", "conv5"], WIDTHS):
        k = KERNELS[name]
        t[name] = [np.zeros((c, cin, k, k), np.float32), np.zeros(c, np.float32)]
        cin = c
    bias = np.zeros(n, np.float32)
    bias[int(np.flatnonzero(u_tab == u)[0])] = LOGIT
    bias[n_u + int(np.flatnonzero(v_tab == v)[0])] = LOGIT
    t["score_fr"] = [np.zeros((n, WIDTHS[4], 1, 1), np.float32), bias]
    t["score_pool3"] = [np.zeros((n, WIDTHS[2], 1, 1), np.float32), np.zeros(n, np.float32)]
    t["score_pool2"] = [np.zeros((n, WIDTHS[1], 1, 1), np.float32), np.zeros(n, np.float32)]
    for name, k in DECONV.items():
        w = np.zeros((n, n, k, k), np.float32)
        w[np.arange(n), np.arange(n)] = 1.0
        t[name] = [w]
    return t


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("output")
    ap.add_argument("u", type=float)
    ap.add_argument("v", type=float)
    ap.add_argument("--n-u", type=int, default=5)
    ap.add_argument("--n-v", type=int, default=7)
    a = ap.parse_args(argv[1:])
    msgs = caffe_messages()
    net = msgs["gongfix.NetParameter"](name="gong-label-fixture")
    order = ["conv1", "conv2", "conv3", "conv4", "conv5", "score_fr", "upscore2", "score_pool3",
             "upscore_pool3", "score_pool2", "upscore_pool2"]
    t = tensors(a.n_u, a.n_v, a.u, a.v)
    for name in order:
        L = net.layer.add(name=name, type="Deconvolution" if name.startswith("upscore") else "Convolution")
        for arr in t[name]:
            B = L.blobs.add()
            B.shape.dim.extend(arr.shape)
            B.data.extend(arr.reshape(-1).tolist())
    with open(a.output, "wb") as f:
        f.write(net.SerializeToString())
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
