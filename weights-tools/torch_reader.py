#!/usr/bin/env python3
"""Torch-free reader of torch.save checkpoints (numpy only).

Reads both containers torch.save has used:
  * legacy (torch < 1.6, or _use_new_zipfile_serialization=False): five pickles in
    a row (magic 0x1950a86a20f9469cfc6c, protocol 1001, sys-info, the object whose
    tensors reference storages by persistent id, the list of storage keys), then
    for each key in that list an int64 element count and the raw storage bytes;
  * zip (torch >= 1.6): <root>/data.pkl with the same persistent ids, each storage
    in <root>/data/<key>.

The pickle is loaded with a restricted Unpickler: only the handful of globals a
state dict needs resolve, each to a function of ours, so a checkpoint cannot run
code. Tensors come back as numpy arrays (copied, C-contiguous) in the order the
file stores them, which matters: torchvision's RAFT and the authors' RAFT
correspond by position, not by name.

Errors are one line: read_checkpoint raises CheckpointError; the command-line
entry point turns that into SystemExit(message).
"""
import collections
import io
import pickle
import struct
import sys
import zipfile

import numpy as np

LEGACY_MAGIC = 0x1950a86a20f9469cfc6c
LEGACY_PROTOCOL = 1001

# torch storage class name -> numpy dtype (byte order applied later).
STORAGE_DTYPES = {
    "FloatStorage": "f4",
    "HalfStorage": "f2",
    "DoubleStorage": "f8",
    "LongStorage": "i8",
    "IntStorage": "i4",
    "ShortStorage": "i2",
    "CharStorage": "i1",
    "ByteStorage": "u1",
    "BoolStorage": "?",
}
# Only these dtypes may appear in a weight checkpoint we convert; the rest are
# known names that we refuse with a clear message rather than misread.
SUPPORTED_STORAGES = ("FloatStorage", "HalfStorage", "DoubleStorage", "LongStorage")


class CheckpointError(Exception):
    """A file that is not a readable torch checkpoint; the message is one line."""


class _StorageType:
    """Stands in for torch.<X>Storage classes in the pickle."""

    def __init__(self, name):
        self.name = name

    def __repr__(self):
        return "torch." + self.name


class _StorageRef:
    """A storage not yet filled: legacy files put the bytes after the pickle."""

    def __init__(self, type_name, key, numel):
        self.type_name = type_name
        self.key = key
        self.numel = numel
        self.array = None  # 1-D numpy array once loaded
        self.view_of = None  # (root _StorageRef, offset, size) for legacy storage views


class _PendingTensor:
    """A tensor whose storage bytes may not have been read yet."""

    def __init__(self, storage, offset, size, stride):
        self.storage = storage
        self.offset = int(offset)
        self.size = tuple(int(s) for s in size)
        self.stride = tuple(int(s) for s in stride)


def _rebuild_tensor_v2(storage, storage_offset, size, stride, requires_grad=False, backward_hooks=None,
                       metadata=None):
    if not isinstance(storage, _StorageRef):
        raise CheckpointError("tensor references something that is not a storage")
    if len(size) != len(stride):
        raise CheckpointError("tensor has %d sizes but %d strides" % (len(size), len(stride)))
    return _PendingTensor(storage, storage_offset, size, stride)


def _rebuild_tensor(storage, storage_offset, size, stride):
    return _rebuild_tensor_v2(storage, storage_offset, size, stride)


def _rebuild_parameter(data, requires_grad=False, backward_hooks=None):
    return data


def _rebuild_parameter_with_state(data, requires_grad=False, backward_hooks=None, state=None):
    return data


_ALLOWED_GLOBALS = {
    ("collections", "OrderedDict"): collections.OrderedDict,
    ("torch._utils", "_rebuild_tensor_v2"): _rebuild_tensor_v2,
    ("torch._utils", "_rebuild_tensor"): _rebuild_tensor,
    ("torch._utils", "_rebuild_parameter"): _rebuild_parameter,
    ("torch._utils", "_rebuild_parameter_with_state"): _rebuild_parameter_with_state,
}


class _RestrictedUnpickler(pickle.Unpickler):
    def __init__(self, f, storages):
        super().__init__(f)
        self._storages = storages  # key -> _StorageRef, shared by every tensor of the file

    def find_class(self, module, name):
        if (module, name) in _ALLOWED_GLOBALS:
            return _ALLOWED_GLOBALS[(module, name)]
        if module == "torch" and name in STORAGE_DTYPES:
            return _StorageType(name)
        if module == "torch" and name.endswith("Storage"):
            raise CheckpointError("unsupported storage type torch.%s" % name)
        raise CheckpointError("checkpoint pickle references %s.%s, which a weight state dict never needs"
                              % (module, name))

    def persistent_load(self, pid):
        if not isinstance(pid, tuple) or len(pid) < 5 or pid[0] != "storage":
            raise CheckpointError("unknown persistent id in checkpoint pickle: %r" % (pid[:1] if isinstance(pid, tuple) else type(pid).__name__))
        stype, key, numel = pid[1], str(pid[2]), pid[4]  # pid[3] is the device location: irrelevant here
        if not isinstance(stype, _StorageType):
            raise CheckpointError("storage %s has no storage type" % key)
        if stype.name not in SUPPORTED_STORAGES:
            raise CheckpointError("unsupported storage type torch.%s (storage %s)" % (stype.name, key))
        ref = self._storages.get(key)
        if ref is None:
            ref = _StorageRef(stype.name, key, int(numel))
            self._storages[key] = ref
        view = pid[5] if len(pid) > 5 else None
        if view is not None:
            # Legacy files could reference a slice of a storage (view_key, offset, size).
            view_key, offset, size = view
            vref = _StorageRef(stype.name, str(view_key), int(size))
            vref.view_of = (ref, int(offset), int(size))
            return vref
        return ref


def _load_pickle(f, storages, what):
    try:
        return _RestrictedUnpickler(f, storages).load()
    except CheckpointError:
        raise
    except EOFError:
        raise CheckpointError("truncated checkpoint: file ends inside the %s" % what)
    except Exception as e:  # any malformed pickle
        if "truncated" in str(e):
            raise CheckpointError("truncated checkpoint: file ends inside the %s" % what)
        raise CheckpointError("cannot unpickle the %s: %s" % (what, str(e).splitlines()[0] if str(e) else type(e).__name__))


def _plain_load(f, what):
    """The small header pickles of the legacy format: plain data only."""
    class NoGlobals(pickle.Unpickler):
        def find_class(self, module, name):
            raise CheckpointError("not a torch checkpoint (header pickle references %s.%s)" % (module, name))
    try:
        return NoGlobals(f).load()
    except CheckpointError:
        raise
    except EOFError:
        raise CheckpointError("truncated checkpoint: file ends inside the %s" % what)
    except Exception:
        raise CheckpointError("not a torch checkpoint (%s is not a pickle)" % what)


def _dtype(type_name, little_endian):
    return np.dtype(("<" if little_endian else ">") + STORAGE_DTYPES[type_name])


def _read_legacy(data):
    f = io.BytesIO(data)
    magic = _plain_load(f, "magic number")
    if magic != LEGACY_MAGIC:
        raise CheckpointError("not a torch checkpoint (wrong magic number)")
    protocol = _plain_load(f, "protocol version")
    if protocol != LEGACY_PROTOCOL:
        raise CheckpointError("unsupported legacy torch.save protocol version %r" % (protocol,))
    sys_info = _plain_load(f, "sys-info")
    if not isinstance(sys_info, dict):
        raise CheckpointError("not a torch checkpoint (sys-info is not a dict)")
    little = bool(sys_info.get("little_endian", True))
    storages = collections.OrderedDict()
    obj = _load_pickle(f, storages, "state dict pickle")
    keys = _plain_load(f, "storage key list")
    if not isinstance(keys, list):
        raise CheckpointError("corrupt checkpoint: storage key list is not a list")
    for key in keys:
        key = str(key)
        head = f.read(8)
        if len(head) < 8:
            raise CheckpointError("truncated checkpoint: storage %s has no element count" % key)
        (numel,) = struct.unpack("<q" if little else ">q", head)
        ref = storages.get(key)
        if ref is None:
            raise CheckpointError("corrupt checkpoint: storage %s is not referenced by the pickle" % key)
        if numel < 0 or (ref.numel >= 0 and numel != ref.numel):
            raise CheckpointError("corrupt checkpoint: storage %s holds %d elements, the pickle says %d"
                                  % (key, numel, ref.numel))
        dt = _dtype(ref.type_name, little)
        raw = f.read(numel * dt.itemsize)
        if len(raw) < numel * dt.itemsize:
            raise CheckpointError("truncated checkpoint: storage %s needs %d bytes, %d left"
                                  % (key, numel * dt.itemsize, len(raw)))
        ref.array = np.frombuffer(raw, dtype=dt)
    return obj


def _read_zip(path_or_bytes):
    try:
        zf = zipfile.ZipFile(path_or_bytes)
        names = zf.namelist()
    except zipfile.BadZipFile as e:
        raise CheckpointError("corrupt or truncated zip checkpoint: %s" % e)
    pkl = [n for n in names if n.endswith("/data.pkl") or n == "data.pkl"]
    if not pkl:
        raise CheckpointError("zip file is not a torch checkpoint (no data.pkl)")
    root = pkl[0][: -len("data.pkl")]
    little = True
    if root + "byteorder" in names:
        little = zf.read(root + "byteorder").strip() != b"big"
    storages = collections.OrderedDict()
    try:
        pickled = zf.read(pkl[0])
    except Exception as e:
        raise CheckpointError("corrupt zip checkpoint: cannot read data.pkl (%s)" % e)
    obj = _load_pickle(io.BytesIO(pickled), storages, "state dict pickle")
    for key, ref in storages.items():
        member = root + "data/" + key
        if member not in names:
            raise CheckpointError("corrupt zip checkpoint: storage %s is missing" % key)
        try:
            raw = zf.read(member)
        except Exception as e:
            raise CheckpointError("corrupt zip checkpoint: cannot read storage %s (%s)" % (key, e))
        dt = _dtype(ref.type_name, little)
        if len(raw) % dt.itemsize or (ref.numel >= 0 and len(raw) // dt.itemsize < ref.numel):
            raise CheckpointError("corrupt zip checkpoint: storage %s has %d bytes for %d elements of %s"
                                  % (key, len(raw), ref.numel, ref.type_name))
        ref.array = np.frombuffer(raw, dtype=dt)
    return obj


def _materialise(t, name):
    ref = t.storage
    base_offset = 0
    if ref.view_of is not None:
        root, base_offset, _size = ref.view_of
        arr = None if root.array is None else root.array[base_offset: base_offset + ref.numel]
    else:
        arr = ref.array
    if arr is None:
        raise CheckpointError("corrupt checkpoint: no data for the storage of %s" % name)
    numel = int(np.prod(t.size)) if t.size else 1
    if numel == 0:
        return np.zeros(t.size, dtype=arr.dtype.newbyteorder("="))
    if any(s < 0 for s in t.stride) or t.offset < 0:
        raise CheckpointError("tensor %s has a negative stride or offset" % name)
    last = t.offset + sum((n - 1) * s for n, s in zip(t.size, t.stride))
    if last >= arr.size:
        raise CheckpointError("tensor %s reaches element %d of a storage of %d (corrupt checkpoint)"
                              % (name, last, arr.size))
    view = np.lib.stride_tricks.as_strided(arr[t.offset:], shape=t.size,
                                           strides=tuple(s * arr.itemsize for s in t.stride), writeable=False)
    # np.array, not ascontiguousarray: the latter turns 0-d tensors into shape (1,).
    return np.array(view, dtype=arr.dtype.newbyteorder("="), order="C", copy=True)


def detect_format(path):
    """'zip', 'legacy' or None (not a torch checkpoint), from the first bytes."""
    with open(path, "rb") as f:
        head = f.read(256)
    if head[:4] == b"PK\x03\x04":
        return "zip"
    # A legacy file starts with the magic number pickled on its own (torch uses
    # protocol 2, \x80\x02\x8a\x0a + 10 bytes, but any protocol is accepted).
    if head[:1] == b"\x80":
        try:
            return "legacy" if _plain_load(io.BytesIO(head), "magic number") == LEGACY_MAGIC else None
        except CheckpointError:
            return None
    return None


def read_checkpoint(path):
    """Returns (format, OrderedDict name -> numpy array) in stored order.

    A checkpoint that wraps its state dict (e.g. {"state_dict": ...} or
    {"model": ...}) is unwrapped when exactly one such entry holds the tensors.
    """
    fmt = detect_format(path)
    if fmt is None:
        raise CheckpointError("%s is not a torch checkpoint (neither zip nor legacy torch.save format)" % path)
    with open(path, "rb") as f:
        data = f.read()
    obj = _read_legacy(data) if fmt == "legacy" else _read_zip(io.BytesIO(data))
    if isinstance(obj, dict) and not any(isinstance(v, _PendingTensor) for v in obj.values()):
        for k in ("state_dict", "model", "model_state_dict", "net"):
            if isinstance(obj.get(k), dict):
                obj = obj[k]
                break
    if not isinstance(obj, dict):
        raise CheckpointError("%s holds a %s, not a state dict" % (path, type(obj).__name__))
    out = collections.OrderedDict()
    for name, t in obj.items():
        if not isinstance(t, _PendingTensor):
            raise CheckpointError("state dict entry %r is a %s, not a tensor" % (name, type(t).__name__))
        out[str(name)] = _materialise(t, name)
    return fmt, out


def main(argv):
    if len(argv) != 2:
        raise SystemExit("usage: torch_reader.py CHECKPOINT  (lists name, dtype, shape of every tensor)")
    try:
        fmt, sd = read_checkpoint(argv[1])
    except CheckpointError as e:
        raise SystemExit("torch_reader: error: %s" % e)
    except OSError as e:
        raise SystemExit("torch_reader: error: cannot read %s: %s" % (argv[1], e.strerror))
    print("format %s, %d tensors, %d elements" % (fmt, len(sd), sum(a.size for a in sd.values())))
    for k, a in sd.items():
        print(k, a.dtype, tuple(a.shape))


if __name__ == "__main__":
    try:
        main(sys.argv)
    except BrokenPipeError:  # listing piped into head
        sys.stderr.close()
