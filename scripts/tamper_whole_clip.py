#!/usr/bin/env python3
"""tamper_whole_clip.py [--shutterscope BIN] [--photo IMG] [--out DIR] [--markdown OUT]

The paper's whole-clip forensic tables (Korcak & Matas, Tables 3 and 4) on
generated clips: for alpha in {0.12, 0.24, 0.36} a clip of a textured
photo, the same clip with frames deleted (synth --drop 2, --drop 3: the
apparent alpha' should be alpha / k) and with every pair interpolated 2x by
frame blending (synth --insert-blended 1) and by warping along the project's
RAFT flow (synth --interpolate 2 --interpolate-method warp): alpha' should
rise, ideally to 2 alpha. Each clip is measured
by `shutterscope estimate` with its defaults. Prints a markdown table.
"""
import argparse
import json
import math
import os
import subprocess
import sys
import tempfile

ALPHAS = [0.12, 0.24, 0.36]
VARIANTS = [("original", [], 1.0), ("deleted k=2", ["--drop", "2"], 0.5), ("deleted k=3", ["--drop", "3"], 1 / 3),
            ("2x blended", ["--insert-blended", "1"], None),
            ("2x warped", ["--interpolate", "2", "--interpolate-method", "warp", "--interpolate-from", "0",
                           "--interpolate-to", "7"], None)]


def main():
    ap = argparse.ArgumentParser(usage=__doc__)
    ap.add_argument("--shutterscope", default="build/shutterscope")
    ap.add_argument("--photo", default="/usr/share/doc/opencv-doc/examples/data/starry_night.jpg")
    ap.add_argument("--out")
    ap.add_argument("--markdown")
    ap.add_argument("--pan", type=float, nargs=2, default=[20.0, 6.0])
    ap.add_argument("--weights", default="weights/raft-small.h5", help="RAFT weights (synth's warping)")
    a = ap.parse_args()
    tmp = a.out or tempfile.mkdtemp(prefix="tamper_tables_")
    os.makedirs(tmp, exist_ok=True)
    rows = []
    for alpha in ALPHAS:
        for name, extra, factor in VARIANTS:
            clip = os.path.join(tmp, "a%.2f_%s" % (alpha, name.replace(" ", "_").replace("=", "")))
            subprocess.run([a.shutterscope, "synth", clip, "--source", a.photo, "--width", "320", "--height", "240",
                            "--frames", "7", "--fps", "15", "--alpha", str(alpha), "--pan-x", str(a.pan[0]),
                            "--pan-y", str(a.pan[1]), "--seed", "3", "--weights", a.weights, "--quiet"] + extra,
                           check=True)
            js = clip + ".json"
            r = subprocess.run([a.shutterscope, "estimate", clip, "--fps", "15", "--quiet", "--json", js],
                               capture_output=True, text=True)
            res = json.load(open(js)) if os.path.exists(js) else {}
            est = res.get("alpha")
            rows.append({"alpha": alpha, "variant": name, "expected": alpha * factor if factor else None,
                         "estimate": est, "verdict": res.get("verdict", "exit %d" % r.returncode),
                         "interval": res.get("interval", {}).get("alpha")})
            print("%.2f %-12s -> %s" % (alpha, name, "%.4f" % est if est is not None else rows[-1]["verdict"]),
                  file=sys.stderr, flush=True)
    lines = ["| alpha | original | deleted k=2 (alpha/2) | deleted k=3 (alpha/3) | 2x blended | 2x warped |",
             "| --- | --- | --- | --- | --- | --- |"]
    for alpha in ALPHAS:
        cells = []
        for name, _, factor in VARIANTS:
            r = next(x for x in rows if x["alpha"] == alpha and x["variant"] == name)
            if r["estimate"] is None:
                cells.append(r["verdict"])
            elif r["expected"] is not None and name != "original":
                cells.append("%.4f (%.4f, %+.4f)" % (r["estimate"], r["expected"], r["estimate"] - r["expected"]))
            else:
                cells.append("%.4f" % r["estimate"])
        lines.append("| %.2f | %s |" % (alpha, " | ".join(cells)))
    text = "\n".join(lines)
    print(text)
    if a.markdown:
        open(a.markdown, "w").write(text + "\n")


if __name__ == "__main__":
    main()
