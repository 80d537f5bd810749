#!/usr/bin/env python3
"""Checkpoints for tests/test_convert.cpp, written with torch itself.

make_test_checkpoints.py OUTDIR writes, from seeded random torchvision models:
  small_{zip,legacy}{,_module}.pth  raft_small state dict in both torch.save
                                    containers, with and without "module."
  large_zip_module.pth              raft_large state dict (zip, "module.")
  small_reference.h5                torch's own values of the small dict under the
                                    authors' names, assigned BY POSITION (the
                                    correspondence the product owner verified),
                                    not through convert.py's name rules
  large_reference.h5                torch's values of the large dict under
                                    torchvision's names (the test maps a few by hand)
  small_views_{zip,legacy}.pth      the small dict as strided/offset views, float64, float16
  small_views_reference.h5          torch's float32 values of those, authors' names by position
  bfloat16.pth                      small dict with one bfloat16 tensor (unsupported storage)
  nan.pth                           small dict with one NaN
  incomplete.pth                    small dict with one tensor dropped, one renamed
  truncated_legacy.pth, truncated_zip.pth   the first 60% of a valid file
  truncated_legacy_pickle.pth       the first 0.1% (ends inside the pickle)
  not_a_checkpoint.pth              plain text
The reference files are shutterscope weight files (model "reference") so the
C++ test reads them with nn::WeightStore. Values are random normals, so no
two tensors are equal by accident.
"""
import collections
import os
import sys

import torch
from torchvision.models.optical_flow import raft_large, raft_small

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import convert  # noqa: E402
import h5_writer  # noqa: E402


def random_state_dict(factory, seed):
    torch.manual_seed(seed)
    sd = factory(weights=None).state_dict()
    g = torch.Generator().manual_seed(seed + 1)
    out = collections.OrderedDict()
    for k, v in sd.items():
        if v.dtype.is_floating_point:
            r = torch.randn(v.shape, generator=g)
            if k.endswith("running_var"):
                r = r.abs() + 0.1
            out[k] = r
        else:
            out[k] = v.clone()
    return out


def with_prefix(sd):
    return collections.OrderedDict(("module." + k, v) for k, v in sd.items())


def truncate(src, dst, frac=0.6):
    with open(src, "rb") as f:
        data = f.read()
    with open(dst, "wb") as f:
        f.write(data[: int(len(data) * frac)])


def main():
    if len(sys.argv) != 2:
        raise SystemExit("usage: make_test_checkpoints.py OUTDIR")
    out = sys.argv[1]
    os.makedirs(out, exist_ok=True)
    torch.set_num_threads(2)
    small = random_state_dict(raft_small, 101)
    for zipped in (True, False):
        for prefixed in (False, True):
            name = "small_%s%s.pth" % ("zip" if zipped else "legacy", "_module" if prefixed else "")
            torch.save(with_prefix(small) if prefixed else small, os.path.join(out, name),
                       _use_new_zipfile_serialization=zipped)
    tv_keys = [k for k in small if not k.endswith("num_batches_tracked")]
    authors = list(convert.authors_raft_manifest("small"))
    assert len(tv_keys) == len(authors)
    ref = collections.OrderedDict((a, small[k].numpy()) for k, a in zip(tv_keys, authors))
    h5_writer.write_weights(os.path.join(out, "small_reference.h5"), "reference", "small",
                            {"converter_version": "test", "source_sha256": "none"}, ref)

    large = random_state_dict(raft_large, 202)
    torch.save(with_prefix(large), os.path.join(out, "large_zip_module.pth"))
    h5_writer.write_weights(os.path.join(out, "large_reference.h5"), "reference", "large",
                            {"converter_version": "test", "source_sha256": "none"},
                            collections.OrderedDict((k, v.numpy()) for k, v in large.items()
                                                    if v.dtype.is_floating_point))

    # The same values stored the awkward ways torch allows: non-contiguous
    # views, views at an offset into a larger storage, float64 and float16
    # storages. The reference is torch's own float32 cast.
    views = collections.OrderedDict()
    for i, (k, v) in enumerate(small.items()):
        if not v.dtype.is_floating_point:
            views[k] = v
            continue
        mode = i % 5
        if mode == 1 and v.dim() >= 2:
            views[k] = v.transpose(0, 1).contiguous().transpose(0, 1)  # same values, strides permuted
        elif mode == 2:
            big = torch.randn(v.numel() + 13, generator=torch.Generator().manual_seed(i))
            big[13:] = v.reshape(-1)
            views[k] = big[13:].view(v.shape)  # storage offset 13
        elif mode == 3:
            views[k] = v.double()
        elif mode == 4:
            views[k] = v.half()
        else:
            views[k] = v
    for zipped in (True, False):
        torch.save(views, os.path.join(out, "small_views_%s.pth" % ("zip" if zipped else "legacy")),
                   _use_new_zipfile_serialization=zipped)
    vref = collections.OrderedDict((a, views[k].float().numpy()) for k, a in zip(tv_keys, authors))
    h5_writer.write_weights(os.path.join(out, "small_views_reference.h5"), "reference", "small",
                            {"converter_version": "test", "source_sha256": "none"}, vref)
    odd = collections.OrderedDict(small)
    odd["update_block.flow_head.conv2.bias"] = small["update_block.flow_head.conv2.bias"].bfloat16()
    torch.save(odd, os.path.join(out, "bfloat16.pth"))

    bad = collections.OrderedDict(small)
    bad["update_block.flow_head.conv1.weight"] = bad["update_block.flow_head.conv1.weight"].clone()
    bad["update_block.flow_head.conv1.weight"][3, 2, 1, 0] = float("nan")
    torch.save(bad, os.path.join(out, "nan.pth"))
    inc = collections.OrderedDict(small)
    del inc["update_block.flow_head.conv2.bias"]
    inc["update_block.flow_head.conv3.weight"] = inc.pop("update_block.flow_head.conv2.weight")
    torch.save(inc, os.path.join(out, "incomplete.pth"))
    truncate(os.path.join(out, "small_legacy.pth"), os.path.join(out, "truncated_legacy.pth"))
    truncate(os.path.join(out, "small_zip.pth"), os.path.join(out, "truncated_zip.pth"))
    truncate(os.path.join(out, "small_legacy.pth"), os.path.join(out, "truncated_legacy_pickle.pth"), 0.001)
    with open(os.path.join(out, "not_a_checkpoint.pth"), "w") as f:
        f.write("this is a text file, not a torch checkpoint\n")
    print("make_test_checkpoints: wrote %s" % out)


if __name__ == "__main__":
    main()
