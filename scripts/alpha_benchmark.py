#!/usr/bin/env python3
"""alpha_benchmark.py DIR [--shutterscope BIN] [--json OUT] [--markdown OUT] [--keep-json DIR] [-- ESTIMATE_ARGS...]

Runs `shutterscope estimate` on every synth clip under DIR (a folder with
ground_truth.json, or a video X.mp4/.avi/.mkv with X.json beside it) and
scores it as the issue "Flow-guided blur length" asks:
  * clips whose true blur (alpha x camera pan per frame) is at least 1.5 px:
    MAE of alpha over all of them (a clip without an estimate counts as a
    miss and is listed), MAE per exposure subset, and the coverage of the 95%
    interval (truth inside it);
  * clips with less blur: the share with a RIGHT verdict, i.e. "insufficient
    blur" with an upper bound that holds (truth below it), or an estimate
    within 0.02 of the truth.
Prints a table per subset and the totals; --json writes every clip's row.
"""
import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time

VIDEO = (".mp4", ".avi", ".mkv")


def clips(root):
    for dirpath, dirs, files in os.walk(root):
        dirs.sort()
        if "ground_truth.json" in files:
            yield dirpath, os.path.join(dirpath, "ground_truth.json")
        for f in sorted(files):
            if f.endswith(VIDEO) and os.path.exists(os.path.join(dirpath, os.path.splitext(f)[0] + ".json")):
                yield os.path.join(dirpath, f), os.path.join(dirpath, os.path.splitext(f)[0] + ".json")


def true_blur_px(truth):
    cam = truth["camera"]
    return truth["alpha"] * math.hypot(cam["pan_x"], cam["pan_y"])


def main():
    ap = argparse.ArgumentParser(usage=__doc__)
    ap.add_argument("dir")
    ap.add_argument("--shutterscope", default="build/shutterscope")
    ap.add_argument("--json")
    ap.add_argument("--markdown")
    ap.add_argument("--keep-json", metavar="DIR", help="keep each clip's estimate JSON there (clip path with / as __)")
    argv = sys.argv[1:]
    extra = argv[argv.index("--") + 1:] if "--" in argv else []
    a = ap.parse_args(argv[:argv.index("--")] if "--" in argv else argv)
    found = sorted(clips(a.dir))
    if not found:
        sys.exit("alpha_benchmark: no clip under %s" % a.dir)
    rows = []
    t0 = time.time()
    with tempfile.TemporaryDirectory() as tmp:
        for i, (clip, truth_path) in enumerate(found):
            truth = json.load(open(truth_path))
            out = os.path.join(tmp, "r.json")
            if os.path.exists(out):
                os.unlink(out)
            cmd = [a.shutterscope, "estimate", clip, "--fps", str(truth["fps"]), "--quiet", "--json", out] + extra
            r = subprocess.run(cmd, capture_output=True, text=True)
            row = {"clip": os.path.relpath(clip, a.dir), "alpha": truth["alpha"], "blur_px": true_blur_px(truth),
                   "subset": truth.get("subset", "%.3f" % truth["alpha"]), "exit": r.returncode}
            # 0: an estimate; 6: insufficient blur or no estimate; 8: blur and
            # motion disagree (a wrong verdict on these unstabilised clips).
            if r.returncode not in (0, 6, 8):
                sys.exit("alpha_benchmark: %s failed (exit %d): %s" % (clip, r.returncode, r.stderr.strip()))
            res = json.load(open(out)) if os.path.exists(out) else {}
            if a.keep_json and res:
                os.makedirs(a.keep_json, exist_ok=True)
                json.dump(res, open(os.path.join(a.keep_json, os.path.relpath(clip, a.dir).replace("/", "__") + ".json"), "w"))
            row["verdict"] = res.get("verdict", "no estimate")
            row["estimate"] = res.get("alpha")
            row["interval"] = res.get("interval", {}).get("alpha")
            row["bound"] = res.get("alpha_upper_bound")
            # Selected patches that overlap the frame's outermost `edge` px
            # (the issue "Real footage" asks that none overlaps the border
            # margin): with the margin, each frame's band per side
            # ("border": left, top, right, bottom); the count against a fixed
            # 8 px band compares runs with and without.
            # A whole-frame pool (`--aggregate frame`, the flow-guided
            # default) covers the band by definition; its band pixels are
            # masked out pixel by pixel, so it is counted apart.
            w, h = res.get("input", {}).get("width"), res.get("input", {}).get("height")

            def whole_frame(p):
                return p["x"] == 0 and p["y"] == 0 and p["size"] == w and p.get("height", p["size"]) == h

            def touching(band_of):
                n = 0
                for f in res.get("frames", []):
                    p = f.get("patch")
                    if not p or w is None or whole_frame(p):
                        continue
                    b = band_of(f)
                    n += (p["x"] < b["left"] or p["y"] < b["top"] or p["x"] + p["size"] > w - b["right"]
                          or p["y"] + p.get("height", p["size"]) > h - b["bottom"])
                return n

            def uniform(e):
                return {"left": e, "top": e, "right": e, "bottom": e}
            row["patches"] = sum(1 for f in res.get("frames", []) if f.get("patch"))
            row["frame_pools"] = sum(1 for f in res.get("frames", []) if f.get("patch") and w and whole_frame(f["patch"]))
            row["patches_in_margin"] = touching(lambda f: f.get("border") or uniform(f.get("border_px", 0)))
            row["patches_within_8px_of_edge"] = touching(lambda f: uniform(8))
            rows.append(row)
            print("%d/%d %s: true %.4f, %s" % (i + 1, len(found), row["clip"], row["alpha"],
                                             ("%.4f" % row["estimate"]) if row["estimate"] is not None else
                                             (row["verdict"] + (" < %.4f" % row["bound"] if row["bound"] else ""))),
                  file=sys.stderr, flush=True)
    secs = time.time() - t0

    def right_low(r):
        if r["estimate"] is not None:
            return abs(r["estimate"] - r["alpha"]) <= 0.02
        return r["verdict"] == "insufficient_blur" and r["bound"] is not None and r["alpha"] < r["bound"]

    big = [r for r in rows if r["blur_px"] >= 1.5]
    low = [r for r in rows if r["blur_px"] < 1.5]
    lines = ["| subset | clips | blur >= 1.5 px: MAE (estimated/clips) | interval coverage | blur < 1.5 px: right verdicts |",
             "| --- | --- | --- | --- | --- |"]
    subsets = sorted({r["subset"] for r in rows}, key=lambda s: min(x["alpha"] for x in rows if x["subset"] == s))
    summary = {"subsets": {}, "seconds": secs}

    def stats(sel_big, sel_low):
        est = [r for r in sel_big if r["estimate"] is not None]
        mae = sum(abs(r["estimate"] - r["alpha"]) for r in est) / len(est) if est else None
        cov = [r for r in est if r["interval"]]
        inside = sum(1 for r in cov if r["interval"][0] <= r["alpha"] <= r["interval"][1])
        right = sum(1 for r in sel_low if right_low(r))
        return {"mae": mae, "estimated": len(est), "big": len(sel_big), "covered": inside, "with_interval": len(cov),
                "right_low": right, "low": len(sel_low)}

    def cell(s):
        m = ("%.4f" % s["mae"]) if s["mae"] is not None else "-"
        c = ("%d/%d" % (s["covered"], s["with_interval"])) if s["with_interval"] else "-"
        l = ("%d/%d" % (s["right_low"], s["low"])) if s["low"] else "-"
        return m + " (%d/%d)" % (s["estimated"], s["big"]), c, l

    for sub in subsets:
        sb = [r for r in big if r["subset"] == sub]
        sl = [r for r in low if r["subset"] == sub]
        s = stats(sb, sl)
        summary["subsets"][sub] = s
        lines.append("| %s | %d | %s | %s | %s |" % ((sub, len(sb) + len(sl)) + cell(s)))
    s = stats(big, low)
    summary["all"] = s
    summary["verdicts"] = {v: sum(1 for r in rows if r["verdict"] == v) for v in sorted({r["verdict"] for r in rows})}
    lines.append("| **all** | %d | %s | %s | %s |" % ((len(rows),) + cell(s)))
    text = "\n".join(lines)
    print(text)
    print("%d clips in %.0f s; estimate args: %s" % (len(rows), secs, " ".join(extra) or "(defaults)"))
    print("selected patches: %d (%d of them whole-frame pools); overlapping their frame's border margin: %d; "
          "within 8 px of the edge: %d" % (
        sum(r["patches"] for r in rows), sum(r["frame_pools"] for r in rows), sum(r["patches_in_margin"] for r in rows),
        sum(r["patches_within_8px_of_edge"] for r in rows)))
    if a.markdown:
        open(a.markdown, "w").write(text + "\n")
    if a.json:
        json.dump({"rows": rows, "summary": summary, "args": extra}, open(a.json, "w"), indent=1)


if __name__ == "__main__":
    main()
