#!/usr/bin/env python3
"""estimate_each_clip.py DIR [--shutterscope BIN] [--csv OUT] [-- ESTIMATE_ARGS...]

Runs `shutterscope estimate` (the paper's defaults unless ESTIMATE_ARGS say
otherwise) on every synth clip under DIR (a folder with ground_truth.json),
and prints, per exposure subset, the MAE of alpha over all clips and split by
whether the estimate carried a warning (see docs/METHOD.md, "Warnings"). It
answers one question `eval` does not: do the warnings point at the clips
whose estimate is wrong?

A clip without estimate (exit 6) is counted apart, as in `eval`. --csv writes
one row per clip: name, true alpha, estimate, warnings.
"""
import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile


def clips(root):
    for dirpath, _, files in os.walk(root):
        if "ground_truth.json" in files:
            yield dirpath


def main():
    ap = argparse.ArgumentParser(usage=__doc__)
    ap.add_argument("dir")
    ap.add_argument("--shutterscope", default="build/shutterscope")
    ap.add_argument("--csv")
    argv = sys.argv[1:]
    extra = argv[argv.index("--") + 1:] if "--" in argv else []
    a = ap.parse_args(argv[:argv.index("--")] if "--" in argv else argv)
    a.estimate_args = extra
    found = sorted(clips(a.dir))
    if not found:
        sys.exit("estimate_each_clip: no clip (ground_truth.json) under %s" % a.dir)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, clip in enumerate(found):
            truth = json.load(open(os.path.join(clip, "ground_truth.json")))
            out = os.path.join(tmp, "r.json")
            cmd = [a.shutterscope, "estimate", clip, "--fps", str(truth["fps"]), "--quiet", "--json", out]
            r = subprocess.run(cmd + a.estimate_args, capture_output=True, text=True)
            name = os.path.relpath(clip, a.dir)
            if r.returncode == 6:
                rows.append((name, truth["alpha"], None, ["no estimate"]))
            elif r.returncode != 0:
                sys.exit("estimate_each_clip: %s failed (exit %d): %s" % (name, r.returncode, r.stderr.strip()))
            else:
                res = json.load(open(out))
                rows.append((name, truth["alpha"], res["alpha"], res["warnings"]))
            print("%d/%d %s" % (i + 1, len(found), name), file=sys.stderr, flush=True)

    def mae(sel):
        e = [abs(est - t) for _, t, est, _ in sel if est is not None]
        return ("%.4f (%d)" % (sum(e) / len(e), len(e))) if e else "- (0)"

    print("| subset (true alpha) | MAE, all clips with an estimate | without warning | with a warning | no estimate |")
    print("|---|---|---|---|---|")
    for alpha in sorted({t for _, t, _, _ in rows}) + [None]:
        sel = [r for r in rows if alpha is None or r[1] == alpha]
        est = [r for r in sel if r[2] is not None]
        print("| %s | %s | %s | %s | %d |" % ("all" if alpha is None else "%.3f" % alpha, mae(est),
                                           mae([r for r in est if not r[3]]), mae([r for r in est if r[3]]),
                                           len(sel) - len(est)))
    if a.csv:
        with open(a.csv + ".tmp", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["clip", "alpha_true", "alpha_estimated", "warnings"])
            for name, t, est, warn in rows:
                w.writerow([name, t, "" if est is None else est, " | ".join(warn)])
        os.replace(a.csv + ".tmp", a.csv)


if __name__ == "__main__":
    main()
