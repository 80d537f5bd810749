#!/usr/bin/python3
"""Writes the fuzz targets' seed corpus, tests/fuzz/corpus/<target>/seed_*.

Small, synthetic files only (nothing from ../shared): valid inputs that reach
each reader's accepting path, and one of each way the readers refuse a file,
so mutations start next to every branch. Run with Debian's python3 (numpy,
h5py, cv2). Inputs that once crashed a target are kept beside the seeds as
crash_* files (written by hand from the fuzzer's artifact, never by this
script), and this script leaves them alone.
usage: /usr/bin/python3 tests/fuzz/make_corpus.py
"""
import io
import os
import struct
import tempfile

import cv2
import h5py
import numpy as np

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "corpus")
rng = np.random.default_rng(2026)


def out(target, name, data):
    d = os.path.join(ROOT, target)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, "seed_" + name), "wb") as f:
        f.write(data)


# --- weights: HDF5 files as weights-tools/convert.py writes them -----------
# h5py's default (libver 'earliest': superblock 0, version-1 object headers)
# has no checksums, so the fuzzer's mutations of a header reach the loader
# instead of all failing one checksum test.
def h5(name, tensors, attrs, extra=None):
    with tempfile.TemporaryDirectory() as tmp:
        p = os.path.join(tmp, "w.h5")
        with h5py.File(p, "w") as f:
            for k, v in attrs.items():
                f.attrs[k] = v
            for k, v in tensors.items():
                f.create_dataset(k, data=v)
            if extra:
                extra(f)
        out("weights", name, open(p, "rb").read())


base_attrs = {"format": "shutterscope-weights", "format_version": 1, "model": "fuzz", "variant": "",
              "converter_version": "1", "source_sha256": "0" * 64}
valid = {"conv.weight": rng.standard_normal((2, 1, 3, 3)).astype(np.float32),
         "conv.bias": rng.standard_normal(2).astype(np.float32),
         "head.weight": rng.standard_normal((3, 2)).astype(np.float32)}
h5("valid.h5", valid, base_attrs)  # matches fuzz_weights.cpp's manifest
h5("float64.h5", {**valid, "conv.bias": valid["conv.bias"].astype(np.float64)}, base_attrs)
h5("int_and_scalar.h5", {**valid, "step": np.int64(7), "idx": np.arange(4, dtype=np.int32)}, base_attrs)
nan = valid["head.weight"].copy()
nan[0, 0] = np.nan
nan[1, 1] = np.inf
h5("nan.h5", {**valid, "head.weight": nan}, base_attrs)
h5("wrong_shape.h5", {**valid, "conv.bias": np.zeros(3, np.float32)}, base_attrs)
h5("missing_extra.h5", {"conv.weight": valid["conv.weight"], "other": np.zeros((1,), np.float32)}, base_attrs)
h5("bad_version.h5", valid, {**base_attrs, "format_version": "1x"})
h5("float_attrs.h5", valid, {**base_attrs, "scale": 0.5, "iters": np.int32(12), "name": np.bytes_(b"fixed")})
h5("no_format.h5", valid, {"model": "fuzz"})
h5("group.h5", valid, base_attrs, extra=lambda f: f.create_group("g").create_dataset("x", data=np.ones(2, np.float32)))
h5("empty_dataset.h5", {**valid, "empty": np.zeros((0, 3), np.float32)}, base_attrs)
h5("chunked_gzip.h5", {}, base_attrs,
   extra=lambda f: [f.create_dataset(k, data=v, chunks=True, compression="gzip") for k, v in valid.items()])
# The models' own checks: blurnet's widths and label tables, raft's variant.
h5("blurnet.h5", {"classes.u": np.linspace(-3, 3, 5, dtype=np.float32),
                  "classes.v": np.linspace(-3, 3, 5, dtype=np.float32)},
   {**base_attrs, "model": "blurnet", "widths": "1,1,1,1,1"})
h5("blurnet_bad_widths.h5", {"classes.u": np.array([1, 0], np.float32)},
   {**base_attrs, "model": "blurnet", "widths": "1,-2,x"})
h5("raft.h5", valid, {**base_attrs, "model": "raft", "variant": "small", "hidden_dim": 96})
h5("blurlength.h5", valid, {**base_attrs, "model": "blurlength", "variant": "v1"})
out("weights", "not_hdf5.bin", b"\x89HDF\r\n\x1a\n" + bytes(64))


# --- flo: Middlebury optical flow files --------------------------------------
def flo(w, h, values=None, tag=202021.25):
    if values is None:
        values = rng.standard_normal(2 * w * h).astype(np.float32) * 5
    return struct.pack("<fii", tag, w, h) + np.asarray(values, np.float32).tobytes()


out("flo", "1x1.flo", flo(1, 1))
out("flo", "3x2.flo", flo(3, 2))
out("flo", "7x5.flo", flo(7, 5))
special = np.array([np.nan, -0.0, np.inf, -np.inf, 1e-45, 3.4e38], np.float32)
out("flo", "special_values.flo", flo(3, 1, special))
out("flo", "trailing_bytes.flo", flo(2, 2) + b"extra")
out("flo", "truncated.flo", flo(4, 4)[:-7])
out("flo", "bad_tag.flo", flo(2, 2, tag=1.0))
out("flo", "zero_width.flo", struct.pack("<fii", 202021.25, 0, 3))
out("flo", "negative.flo", struct.pack("<fii", 202021.25, -1, 3) + bytes(24))
out("flo", "header_only.flo", struct.pack("<fii", 202021.25, 4, 4))
out("flo", "short.flo", struct.pack("<f", 202021.25))


# --- frames: archives of frame files, see fuzz_frames.cpp ---------------------
EXT = [".png", ".jpg", ".ppm", ".pgm", ".bmp", ".tif", ".webp", ".jpeg",
       ".PNG", ".JPG", ".tiff", ".PPM", ".txt", ".flo", ".bmp", ".png"]


def encoded(img, ext):
    ok, buf = cv2.imencode(ext.lower(), img)
    assert ok, ext
    return buf.tobytes()


def record(number, ext, data):
    assert len(data) < 65536
    return bytes([number << 4 | EXT.index(ext)]) + struct.pack("<H", len(data)) + data


def frame(w, h, c=3):
    return rng.integers(0, 256, (h, w, c) if c > 1 else (h, w), dtype=np.uint8)


out("frames", "png3.bin", b"".join(record(i, ".png", encoded(frame(8, 6), ".png")) for i in range(3)))
out("frames", "mixed_formats.bin", record(0, ".ppm", encoded(frame(6, 4), ".ppm")) +
    record(1, ".bmp", encoded(frame(6, 4), ".bmp")) + record(2, ".pgm", encoded(frame(6, 4, 1), ".pgm")) +
    record(3, ".tif", encoded(frame(6, 4), ".tif")) + record(4, ".jpg", encoded(frame(6, 4), ".jpg")))
out("frames", "size_differs.bin", record(0, ".png", encoded(frame(8, 6), ".png")) +
    record(1, ".png", encoded(frame(6, 8), ".png")))
out("frames", "rgba_webp.bin", record(0, ".png", encoded(frame(5, 5, 4), ".png")) +
    record(1, ".webp", encoded(frame(5, 5), ".webp")) + record(2, ".txt", b"not a frame"))
out("frames", "corrupt.bin", record(0, ".png", encoded(frame(4, 4), ".png")[:40]) +
    record(1, ".png", encoded(frame(4, 4), ".png")))
out("frames", "one_frame.bin", record(0, ".ppm", encoded(frame(3, 3), ".ppm")))
out("frames", "not_images.bin", record(0, ".txt", b"hello") + record(1, ".flo", flo(1, 1)))
out("frames", "five_ppm.bin", b"".join(record(i, ".PPM", encoded(frame(4, 3), ".ppm")) for i in range(5)))


# --- cli: argument lists, one per line ----------------------------------------
cli = {
    "help": ["--help"],
    "version": ["--version"],
    "none": [],
    "estimate": ["estimate", "clip.mp4", "--json", "out.json", "--csv", "out.csv", "--fps", "29.97", "--threads", "2"],
    "estimate_full": ["estimate", "frames/", "--patch", "30", "--max-angle", "360", "--raft", "large", "--blur",
                      "paper", "--border", "auto", "--start", "3", "--stride", "2", "--max-frames", "10",
                      "--min-anisotropy", "0.3", "--across-probes", "128", "--motion-points", "48", "--quiet"],
    "estimate_bad_number": ["estimate", "clip.mp4", "--fps", "abc"],
    "estimate_help": ["estimate", "--help"],
    "tamper": ["tamper", "clip.mp4", "--json", "t.json", "--plot", "t.png", "--expected-alpha", "0.5", "--quiet"],
    "tamper_track": ["tamper", "--track", "t.json", "--exposure", "0.01", "--fps", "25"],
    "flow": ["flow", "a.png", "b.png", "-o", "out.flo", "--png", "out.png", "--iters", "12", "--corr",
             "alternate", "--corr-budget", "32"],
    "flow_bad_iters": ["flow", "a.png", "b.png", "-o", "out.flo", "--iters", "0"],
    "blur": ["blur", "img.png", "-o", "b.h5", "--png", "b.png", "--arrows", "--decode", "subpixel", "--tile", "64"],
    "blur_direction": ["blur", "img.png", "--direction", "45", "-o", "b.h5"],
    "blur_along": ["blur", "img.png", "--along", "f.flo", "--stride", "4", "-o", "b.h5"],
    "synth": ["synth", "out", "--alpha", "0.5", "--fps", "30", "--drop", "3", "--interpolate", "2",
              "--interpolate-method", "warp"],
    "eval": ["eval", "dataset/", "--raft", "small", "--max-frames", "5"],
    "two_subcommands": ["flow", "a", "b", "-o", "c", "estimate", "x"],
    "equals": ["estimate", "--fps=30", "clip.mp4", "--", "--json"],
}
for name, argv in cli.items():
    out("cli", name + ".txt", "\n".join(argv).encode())
print("corpus written under", ROOT)
