"""Writes shutterscope HDF5 files atomically (h5py + numpy only).

write_weights() produces the weight scheme read by nn/weights.h (format_version 1):
root attributes format, format_version, model, variant plus the caller's attrs
(converter_version, source_sha256, hyper-parameters), and one float32 root
dataset per tensor named as in the authors' state dict. write_h5() is the
generic part (any dtypes, any attrs), also used for golden fixtures.

Both write OUT.tmp next to OUT and os.replace it over OUT, so a reader never
sees a half-written file and a failure leaves no OUT behind.
"""
import os

import h5py
import numpy as np

FORMAT = "shutterscope-weights"
FORMAT_VERSION = 1


class WriteError(Exception):
    """One-line reason a file could not be written."""


def _attr_value(key, v):
    # Attributes the C++ side reads as strings/ints/floats: keep them scalar.
    if isinstance(v, (bool, np.bool_)):
        return np.int64(int(v))
    if isinstance(v, (int, np.integer)):
        return np.int64(v)
    if isinstance(v, (float, np.floating)):
        return np.float64(v)
    if isinstance(v, str):
        return str(v)  # plain str: subclasses (torch.__version__) would reach h5py as numpy unicode
    raise WriteError("attribute %s has unsupported type %s" % (key, type(v).__name__))


def write_h5(out_path, attrs, datasets, compress=False):
    """attrs: dict of scalars/strings; datasets: ordered dict name -> numpy array.

    compress: gzip level 9 with the shuffle filter on every non-scalar dataset
    (shuffle groups the bytes of each float, which is what makes quantised
    weights compress well).
    """
    tmp = out_path + ".tmp"
    try:
        with h5py.File(tmp, "w", track_order=True) as f:
            for k, v in attrs.items():
                f.attrs[k] = _attr_value(k, v)
            for name, arr in datasets.items():
                if not name or "/" in name:
                    raise WriteError("dataset name %r is not a plain root name" % name)
                arr = np.asarray(arr)
                if compress and arr.ndim > 0 and arr.size > 1:
                    f.create_dataset(name, data=arr, compression="gzip", compression_opts=9, shuffle=True,
                                     track_times=False)
                else:
                    f.create_dataset(name, data=arr, track_times=False)
        os.replace(tmp, out_path)
    except BaseException as e:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(e, WriteError):
            raise
        if isinstance(e, OSError):
            raise WriteError("cannot write %s: %s" % (out_path, e.strerror or str(e).splitlines()[0]))
        raise


def write_weights(out_path, model, variant, attrs, tensors, compress=False):
    """The shutterscope weight scheme: every tensor float32, finite, root-level.

    model: "raft" | "blurnet"; variant: e.g. "small"; attrs must include
    converter_version and source_sha256 (the scheme requires both).
    """
    for k in ("converter_version", "source_sha256"):
        if k not in attrs:
            raise WriteError("weight file attribute %s is required" % k)
    root = {"format": FORMAT, "format_version": FORMAT_VERSION, "model": model, "variant": variant}
    for k, v in attrs.items():
        if k in root:
            raise WriteError("attribute %s is set by the writer itself" % k)
        root[k] = v
    data = {}
    for name, arr in tensors.items():
        a = np.asarray(arr)
        if a.dtype.kind not in "fiub":
            raise WriteError("tensor %s has dtype %s, not numeric" % (name, a.dtype))
        a32 = a.astype(np.float32)
        bad = int(np.count_nonzero(~np.isfinite(a32)))
        if bad:
            raise WriteError("tensor %s has %d NaN/Inf values" % (name, bad))
        data[name] = a32
    write_h5(out_path, root, data, compress=compress)
