#!/usr/bin/env python3
"""convert_caffe.py IN.caffemodel OUT.h5 [--n-u N] [--u-classes LIST] [--v-classes LIST] [--v-axis down|up]

Caffe blur-classifier weights (Gong et al. 2017 deploy net, or any width of
it) -> shutterscope HDF5. Parses the protobuf WIRE FORMAT itself (numpy +
struct only, no Caffe, no protobuf runtime):

  NetParameter        1 name, 100 layer (V2 LayerParameter), 2 layers (legacy V1LayerParameter)
  LayerParameter      1 name, 2 type (string), 7 blobs
  V1LayerParameter    4 name, 5 type (enum), 6 blobs
  BlobProto           1 num, 2 channels, 3 height, 4 width (legacy 4-D shape),
                      5 data (float32, packed or unpacked), 7 shape (BlobShape),
                      8 double_data
  BlobShape           1 dim (int64, packed or unpacked)

Every other field is skipped by wire type, so prototxt parameters, phases
and diffs never matter. Layers are matched by the Caffe names of the deploy
net (conv1..conv5, score_fr, upscore2, score_pool3, upscore_pool3,
score_pool2, upscore_pool2); a Scale layer scale_pool3 / scale_pool2 with a
blob, when present, is checked and any factor other than Caffe's 0.01 /
0.0001 is folded into the score_pool weights (the C++ net applies the
standard factors). Deconvolution biases must be absent or zero.

Label tables (never released with the Caffe model): u = 0..n_u-1 px and
v = -(n_v-1)/2..(n_v-1)/2 px unless --u-classes/--v-classes give them
(comma lists, or start:stop:step inclusive). n_u defaults to 39 when the net
has Gong's 112 classes, else it is required.

Which way v points (--v-axis, default down). The engine's K = (kx, ky) has
y DOWN (image rows), like the flow. Gong's released synthesis code
(donggong1/motion-flow-syn) labels with y down too, as far as the label
means the blur it rendered, which is what a net trained on it learns:
  * script_data_gen.m stores the label map as (mf.mu, mf.mv) ('uv_half':
    both negated where mu < 0, so u >= 0) and renders the blurred image from
    the same field through `[mag, ori] = mfuv2mo(-mf.mv, mf.mu)` and
    gen_blurry_img -> motionBlurConv(x, mag, ori);
  * utils/mfuv2mo.m: ori = atan(v ./ u) in degrees, moved into [0, 180);
    with u = -mv, v = mu that is atan(mu / -mv);
  * conv_opt/motionBlurConv.cc weights the offsets (l, k) with
    |l cos(ori) + k sin(ori)| <= 1, where l is added to the column index and
    k to the row index of the MATLAB (column-major) image: a line along
    (dx, dy_down) = (sin ori, -cos ori), which for ori = atan(mu / -mv) is
    parallel to (mu, mv).
So label (u, v) is a blur along (u, v) in image coordinates with y down:
no mirror. gen_mf.m does count rows upwards (`ty_line = [h:-1:1]'...`,
`tmph = (1+h-hcoor)-...`), but only to shape the random field it draws;
the field is then rendered, and labelled, as above (docs/WEIGHTS.md,
"Gong's v axis", has the lines and a check). --v-axis up is for nets whose v
labels count upwards: their v classes are mirrored (channel order
reversed, values negated) so the engine reads y down. The choice is
recorded as the attribute source_v_axis.
"""
import hashlib
import os
import struct
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.dirname(HERE))

CONVERTER_VERSION = "blurnet-caffe 2"  # 2: source_v_axis, --v-axis
CONV_LAYERS = ["conv1", "conv2", "conv3", "conv4", "conv5"]
SCORE_LAYERS = ["score_fr", "score_pool3", "score_pool2"]
DECONV_LAYERS = {"upscore2": 4, "upscore_pool3": 4, "upscore_pool2": 8}
SCALE_LAYERS = {"scale_pool3": ("score_pool3", 0.01), "scale_pool2": ("score_pool2", 0.0001)}
KERNELS = {"conv1": 7, "conv2": 5, "conv3": 3, "conv4": 3, "conv5": 3}


class ConvertError(Exception):
    """One-line reason the conversion was refused."""


# --------------------------------------------------------------------------
# Protobuf wire format
# --------------------------------------------------------------------------

def _varint(buf, p):
    r, shift = 0, 0
    while True:
        if p >= len(buf):
            raise ConvertError("truncated varint at byte %d" % p)
        b = buf[p]
        p += 1
        r |= (b & 0x7F) << shift
        if not b & 0x80:
            return r, p
        shift += 7
        if shift > 70:
            raise ConvertError("malformed varint at byte %d" % p)


def _field_at(buf, p):
    """One field at byte p -> (field_number, wire_type, value, next p).

    value: int for varints, bytes-like for length-delimited, raw 4/8 bytes
    for fixed32/fixed64."""
    start = p
    tag, p = _varint(buf, p)
    fn, wt = tag >> 3, tag & 7
    if fn == 0:
        raise ConvertError("field number 0 at byte %d" % start)
    if wt == 0:
        v, p = _varint(buf, p)
    elif wt == 1:
        v, p = buf[p:p + 8], p + 8
    elif wt == 2:
        ln, p = _varint(buf, p)
        v, p = buf[p:p + ln], p + ln
    elif wt == 5:
        v, p = buf[p:p + 4], p + 4
    else:
        raise ConvertError("unsupported wire type %d (groups) at byte %d" % (wt, start))
    if p > len(buf):
        raise ConvertError("message truncated (field %d runs past the end)" % fn)
    return fn, wt, v, p


def fields(buf):
    """Yields (field_number, wire_type, value) over one message."""
    p = 0
    while p < len(buf):
        fn, wt, v, p = _field_at(buf, p)
        yield fn, wt, v


def _packed_varints(b):
    out, p = [], 0
    while p < len(b):
        v, p = _varint(b, p)
        out.append(v)
    return out


def _signed64(v):
    return v - (1 << 64) if v >= 1 << 63 else v


def parse_blob(buf):
    """BlobProto -> float32 ndarray with its shape (BlobShape or legacy 4-D)."""
    legacy = {1: 0, 2: 0, 3: 0, 4: 0}
    has_legacy = False
    dims = None
    chunks, dchunks = [], []
    p, n = 0, len(buf)
    it_buf = bytes(buf)
    while p < n:
        if it_buf[p] == 0x2D:  # tag of field 5, wire type 5
            # Unpacked floats: a run of [tag 0x2d][4 bytes]; read the whole run at once.
            run = np.frombuffer(it_buf, np.uint8, count=(n - p) // 5 * 5, offset=p).reshape(-1, 5)
            k = int(np.argmin(run[:, 0] == 0x2D)) if not np.all(run[:, 0] == 0x2D) else len(run)
            if k == 0:
                raise ConvertError("blob truncated inside an unpacked float")
            chunks.append(np.ascontiguousarray(run[:k, 1:]).view("<f4").reshape(-1))
            p += 5 * k
            continue
        fn2, wt2, v, p = _field_at(it_buf, p)
        if fn2 in legacy and wt2 == 0:
            legacy[fn2] = v
            has_legacy = True
        elif fn2 == 5 and wt2 == 2:
            if len(v) % 4:
                raise ConvertError("packed float data of %d bytes" % len(v))
            chunks.append(np.frombuffer(bytes(v), "<f4"))
        elif fn2 == 8 and wt2 == 2:
            dchunks.append(np.frombuffer(bytes(v), "<f8"))
        elif fn2 == 8 and wt2 == 1:
            dchunks.append(np.frombuffer(bytes(v), "<f8"))
        elif fn2 == 7 and wt2 == 2:
            dims = []
            for f3, w3, v3 in fields(v):
                if f3 == 1 and w3 == 2:
                    dims += [_signed64(x) for x in _packed_varints(v3)]
                elif f3 == 1 and w3 == 0:
                    dims.append(_signed64(v3))
    if chunks:
        data = np.concatenate(chunks).astype(np.float32)
    elif dchunks:
        data = np.concatenate(dchunks).astype(np.float32)
    else:
        data = np.zeros(0, np.float32)
    if dims is not None:
        shape = tuple(int(d) for d in dims)
    elif has_legacy:
        shape = tuple(int(legacy[k]) for k in (1, 2, 3, 4))
    else:
        shape = (data.size,)
    if int(np.prod(shape)) != data.size:
        raise ConvertError("blob shape %s does not match its %d values" % (shape, data.size))
    return data.reshape(shape)


def parse_net(buf):
    """-> (layers: ordered list of (name, type, [blobs]), format 'v2'|'v1')."""
    layers, fmt = [], None
    for fn, wt, v in fields(buf):
        if wt != 2 or fn not in (100, 2):
            continue
        this = "v2" if fn == 100 else "v1"
        fmt = fmt or this
        name_f, type_f, blob_f = (1, 2, 7) if fn == 100 else (4, 5, 6)
        name, typ, blobs = None, None, []
        for f2, w2, v2 in fields(v):
            if f2 == name_f and w2 == 2:
                name = bytes(v2).decode("utf-8", "replace")
            elif f2 == type_f:
                typ = bytes(v2).decode("utf-8", "replace") if w2 == 2 else int(v2)
            elif f2 == blob_f and w2 == 2:
                blobs.append(parse_blob(v2))
        layers.append((name, typ, blobs))
    if not layers:
        raise ConvertError("no layers found: not a Caffe NetParameter (V1 'layers' or V2 'layer')")
    return layers, fmt


# --------------------------------------------------------------------------
# Mapping to the blur net
# --------------------------------------------------------------------------

def _as4(b):
    if b.ndim == 4:
        return b
    raise ConvertError("expected a 4-D weight blob, got shape %s" % (b.shape,))


def _table(spec):
    if ":" in spec:
        a, b, s = (float(x) for x in spec.split(":"))
        n = int(round((b - a) / s)) + 1
        return np.arange(n, dtype=np.float64) * s + a
    return np.array([float(x) for x in spec.split(",")])


def mirror_v(t, n_u):
    """Reverses the v classes of every class-indexed tensor and negates the v
    table: a net whose channel j meant v_j upwards then means -v_j downwards,
    with the table still increasing. score_* are (classes, cin, 1, 1) with
    (classes,) biases; the deconvolutions are (classes in, classes out, k, k)."""
    n = n_u + len(t["classes.v"])
    perm = np.concatenate([np.arange(n_u), n_u + np.arange(n - n_u)[::-1]])
    for name in SCORE_LAYERS:
        t[name + ".weight"] = np.ascontiguousarray(t[name + ".weight"][perm])
        t[name + ".bias"] = np.ascontiguousarray(t[name + ".bias"][perm])
    for name in DECONV_LAYERS:
        t[name + ".weight"] = np.ascontiguousarray(t[name + ".weight"][perm][:, perm])
    t["classes.v"] = np.ascontiguousarray(-t["classes.v"][::-1]) + np.float32(0)  # no -0 in the table


def net_tensors(layers, n_u=None, u_spec=None, v_spec=None, v_axis="down"):
    by = {}
    for name, typ, blobs in layers:
        if not blobs:
            continue
        if name in by:
            raise ConvertError("layer %s appears twice with weights" % name)
        by[name] = blobs
    known = set(CONV_LAYERS) | set(SCORE_LAYERS) | set(DECONV_LAYERS) | set(SCALE_LAYERS)
    extra = sorted(set(by) - known)
    if extra:
        raise ConvertError("unexpected layers with weights: %s" % ", ".join(extra))
    missing = [n for n in CONV_LAYERS + SCORE_LAYERS + list(DECONV_LAYERS) if n not in by]
    if missing:
        raise ConvertError("missing layers: %s" % ", ".join(missing))
    t = {}
    widths = []
    cin = 3
    for name in CONV_LAYERS + SCORE_LAYERS:
        blobs = by[name]
        if len(blobs) != 2:
            raise ConvertError("layer %s has %d blobs, expected weight and bias" % (name, len(blobs)))
        w = _as4(blobs[0])
        b = blobs[1].reshape(-1)
        k = KERNELS.get(name, 1)
        if w.shape[2:] != (k, k):
            raise ConvertError("layer %s has a %dx%d kernel, expected %dx%d" % (name, w.shape[2], w.shape[3], k, k))
        if b.size != w.shape[0]:
            raise ConvertError("layer %s bias has %d values for %d outputs" % (name, b.size, w.shape[0]))
        if name in CONV_LAYERS:
            if w.shape[1] != cin:
                raise ConvertError("layer %s reads %d channels, expected %d" % (name, w.shape[1], cin))
            cin = w.shape[0]
            widths.append(int(w.shape[0]))
        t[name + ".weight"] = w.astype(np.float32)
        t[name + ".bias"] = b.astype(np.float32)
    c1, c2, c3, c4, c5 = widths
    n = t["score_fr.weight"].shape[0]
    for name, cexp in [("score_fr", c5), ("score_pool3", c3), ("score_pool2", c2)]:
        w = t[name + ".weight"]
        if w.shape[0] != n or w.shape[1] != cexp:
            raise ConvertError("layer %s has shape %s, expected (%d, %d, 1, 1)" % (name, w.shape, n, cexp))
    for name, k in DECONV_LAYERS.items():
        blobs = by[name]
        if len(blobs) == 2 and np.any(blobs[1] != 0):
            raise ConvertError("deconvolution %s has a non-zero bias; the deploy net has none" % name)
        if len(blobs) not in (1, 2):
            raise ConvertError("layer %s has %d blobs" % (name, len(blobs)))
        w = _as4(blobs[0])
        if w.shape != (n, n, k, k):
            raise ConvertError("deconvolution %s has shape %s, expected (%d, %d, %d, %d)" % (name, w.shape, n, n, k, k))
        t[name + ".weight"] = w.astype(np.float32)
    for name, (target, std) in SCALE_LAYERS.items():
        if name in by:
            s = by[name][0].reshape(-1)
            if s.size != 1:
                raise ConvertError("scale layer %s is not a single factor (%d values)" % (name, s.size))
            t[target + ".weight"] = (t[target + ".weight"].astype(np.float64) * (float(s[0]) / std)).astype(np.float32)
    if n_u is None:
        if n != 112:
            raise ConvertError("the net has %d classes; give --n-u (Gong's split 39/73 needs 112)" % n)
        n_u = 39
    n_v = n - n_u
    if not 2 <= n_u < n - 1:
        raise ConvertError("--n-u %d leaves no valid v table for %d classes" % (n_u, n))
    u = _table(u_spec) if u_spec else np.arange(n_u, dtype=np.float64)
    if v_spec:
        v = _table(v_spec)
    else:
        if n_v % 2 != 1:
            raise ConvertError("n_v = %d is even: give --v-classes" % n_v)
        v = np.arange(n_v, dtype=np.float64) - (n_v - 1) / 2
    if len(u) != n_u or len(v) != n_v:
        raise ConvertError("label tables have %d/%d entries, the net has %d/%d" % (len(u), len(v), n_u, n_v))
    if np.any(np.diff(u) <= 0) or np.any(np.diff(v) <= 0):
        raise ConvertError("label tables must be strictly increasing")
    t["classes.u"] = u.astype(np.float32)
    t["classes.v"] = v.astype(np.float32)
    if v_axis == "up":
        mirror_v(t, n_u)
    elif v_axis != "down":
        raise ConvertError("--v-axis must be down or up, not %s" % v_axis)
    return t, widths


def convert(in_path, out_path, n_u=None, u_spec=None, v_spec=None, v_axis="down"):
    import h5_writer
    if not os.path.isfile(in_path):
        raise ConvertError("input not found: %s" % in_path)
    with open(in_path, "rb") as f:
        buf = f.read()
    layers, fmt = parse_net(memoryview(buf))
    tensors, widths = net_tensors(layers, n_u, u_spec, v_spec, v_axis)
    variant = "caffe-original" if tuple(widths) == (96, 256, 512, 512, 1024) else "caffe"
    attrs = {
        "converter_version": CONVERTER_VERSION,
        "source_sha256": hashlib.sha256(buf).hexdigest(),
        "source_format": "caffemodel-" + fmt,
        "widths": ",".join(str(w) for w in widths),
        "n_u": len(tensors["classes.u"]),
        "n_v": len(tensors["classes.v"]),
        "label_tables": "assumed" if not (u_spec or v_spec) else "given",
        "source_v_axis": v_axis,
    }
    try:
        h5_writer.write_weights(out_path, "blurnet", variant, attrs, tensors)
    except h5_writer.WriteError as e:
        raise ConvertError(str(e))
    return "wrote %s: blurnet %s (widths %s, %d+%d classes) from %s" % (
        out_path, variant, attrs["widths"], attrs["n_u"], attrs["n_v"], attrs["source_format"])


def main(argv):
    import argparse
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("input")
    ap.add_argument("output")
    ap.add_argument("--n-u", type=int)
    ap.add_argument("--u-classes")
    ap.add_argument("--v-classes")
    ap.add_argument("--v-axis", choices=["down", "up"], default="down",
                    help="which way the source's v labels point (Gong's: down, see the module docstring)")
    a = ap.parse_args(argv[1:])
    try:
        print(convert(a.input, a.output, a.n_u, a.u_classes, a.v_classes, a.v_axis))
    except (ConvertError, ValueError) as e:
        print("convert_caffe.py: error: %s" % e, file=sys.stderr)
        return 1
    except OSError as e:
        print("convert_caffe.py: error: %s: %s" % (e.filename or a.input, e.strerror), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
