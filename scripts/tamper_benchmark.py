#!/usr/bin/env python3
"""tamper_benchmark.py [--shutterscope BIN] [--weights RAFT.h5] [--photos DIR] [--out DIR]
                       [--seeds N] [--controls N] [--json OUT] [--markdown OUT] [--oracle] [--alpha-only]

Localisation and false alarms of `shutterscope tamper` (the issue "Forensics")
on generated clips with ground truth. Each clip is a 320x240 pan over a photo
of --photos (mirrored beyond its edges: synth --mirror-photo, so a long pan
stays textured) with two moving discs, alpha in {0.24, 0.36, 0.5} and a pan
of 10-14 px per frame in a random direction; the seed picks all of these.

Kinds, each tampered over a middle segment of 20 output pairs with at
least 19 untampered pairs on either side:
  delete2, delete3  synth --delete-factor k over output frames 20-40
  blend2            2x interpolation by frame blending of rendered frames 20-30
  blend4            4x by blending, rendered frames 20-25
  warp2             2x interpolation by warping along the project's RAFT flow
  warp4             4x by warping, rendered frames 20-25
  duplicate         every second rendered frame repeated in frames 20-40
  control           untampered (--controls of them)

Per clip: the pairs the tool flags (every pair in a segment that is neither
consistent nor undecided) against the true tampered pairs
(ground_truth.json's tampered_segments): IoU, and whether a flagged segment
that overlaps the truth has the right kind (and factor, for deletion). With
--oracle each clip is also measured with the exact blur from the ground
truth (tamper --blur-oracle). Measurements are cached in --out: a rerun
only measures what is missing, and scores segments recomputed from the
cached per-pair records (tamper --track).
"""
import argparse
import json
import math
import os
import random
import subprocess
import sys

KINDS = {
    "delete2": (["--delete-factor", "2", "--delete-from", "20", "--delete-to", "40"], 60),
    "delete3": (["--delete-factor", "3", "--delete-from", "20", "--delete-to", "40"], 60),
    "blend2": (["--interpolate", "2", "--interpolate-method", "blend", "--interpolate-from", "20",
                "--interpolate-to", "30"], 60),
    "blend4": (["--interpolate", "4", "--interpolate-method", "blend", "--interpolate-from", "20",
                "--interpolate-to", "25"], 45),
    "warp2": (["--interpolate", "2", "--interpolate-method", "warp", "--interpolate-from", "20",
               "--interpolate-to", "30"], 60),
    "warp4": (["--interpolate", "4", "--interpolate-method", "warp", "--interpolate-from", "20",
               "--interpolate-to", "25"], 45),
    "duplicate": (["--duplicate", "2", "--duplicate-from", "20", "--duplicate-to", "40"], 60),
    "control": ([], 60),
}
# Seeds per kind (fixed, so adding a kind changes no other clip).
SEED_BASE = {"delete2": 100, "delete3": 200, "blend2": 300, "warp2": 400, "warp4": 500, "duplicate": 600,
             "blend4": 700}
# The segment kinds tamper may rightly give for each true kind.
RIGHT_KIND = {"deletion": {"deletion"}, "interpolation": {"interpolation", "blur_motion_disagree"},
              "duplicate": {"duplication"}}


def truth_pairs(truth):
    pairs = set()
    for s in truth.get("tampered_segments") or []:
        pairs.update(range(s["first"], s["last"] + 1))
    return pairs


def score(truth, report):
    """IoU of flagged and true pairs, and whether the overlapping flagged segments have the right kind."""
    true = truth_pairs(truth)
    flagged, right, wrong = set(), 0, 0
    for seg in report.get("segments", []):
        if seg["kind"] in ("consistent", "undecided"):
            continue
        span = set(range(seg["first_frame"], seg["last_frame"] + 1))
        flagged |= span
        if not (span & true):
            continue
        ok = False
        for t in truth["tampered_segments"]:
            if not span & set(range(t["first"], t["last"] + 1)):
                continue
            ok = seg["kind"] in RIGHT_KIND[t["kind"]] and (t["kind"] != "deletion" or seg["factor"] == t["factor"])
        right += ok
        wrong += not ok
    union = true | flagged
    iou = len(true & flagged) / len(union) if union else 1.0
    return {"iou": iou, "flagged_pairs": len(flagged), "true_pairs": len(true), "kind_right": right > 0 and wrong == 0,
            "suspicious": report.get("verdict") == "suspicious", "verdict": report.get("verdict")}


def run(cmd):
    return subprocess.run(cmd, capture_output=True, text=True)


def main():
    ap = argparse.ArgumentParser(usage=__doc__)
    ap.add_argument("--shutterscope", default="build/shutterscope")
    ap.add_argument("--weights", default="weights/raft-small.h5")
    ap.add_argument("--photos", default="../shared/data/images/bsds500-test")
    ap.add_argument("--out", default="build/tamper_bench")
    ap.add_argument("--seeds", type=int, default=8, help="clips per tampered kind")
    ap.add_argument("--controls", type=int, default=24, help="untampered clips")
    ap.add_argument("--kinds", default=",".join(KINDS))
    ap.add_argument("--seed-offset", type=int, default=0,
                    help="added to every seed: a fresh set of clips (the thresholds were set on offset 0)")
    ap.add_argument("--oracle", action="store_true", help="also measure with the exact blur (--blur-oracle)")
    ap.add_argument("--alpha-only", action="store_true",
                    help="score tamper --alpha-only (segments by alpha alone, without the motion as a witness)")
    ap.add_argument("--json")
    ap.add_argument("--markdown")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    modes = [("default", [])] + ([("oracle", ["--blur-oracle"])] if a.oracle else [])
    rows = []
    for kind in a.kinds.split(","):
        extra, frames = KINDS[kind]
        n = a.controls if kind == "control" else a.seeds
        for i in range(n):
            seed = a.seed_offset + (1000 + i if kind == "control" else SEED_BASE[kind] + i)
            rnd = random.Random(seed)
            alpha = rnd.choice([0.24, 0.36, 0.5])
            speed, ang = rnd.uniform(10, 14), rnd.uniform(0, 6.283185307)
            px, py = speed * math.cos(ang), speed * math.sin(ang)
            clip = os.path.join(a.out, "%s_%02d" % (kind, i))
            if not os.path.exists(os.path.join(clip, "ground_truth.json")):
                r = run([a.shutterscope, "synth", clip, "--source", a.photos, "--width", "320", "--height", "240",
                         "--frames", str(frames), "--alpha", str(alpha), "--pan-x", "%.3f" % px, "--pan-y", "%.3f" % py,
                         "--seed", str(seed), "--mirror-photo", "--weights", a.weights, "--quiet"] + extra)
                if r.returncode:
                    sys.exit("synth failed for %s: %s" % (clip, r.stderr.strip()))
            truth = json.load(open(os.path.join(clip, "ground_truth.json")))
            row = {"clip": os.path.basename(clip), "kind": kind, "alpha": alpha, "pan": [round(px, 2), round(py, 2)],
                   "true_segments": truth.get("tampered_segments")}
            for mode, flags in modes:
                js = os.path.join(a.out, "%s_%02d.%s.json" % (kind, i, mode))
                if not os.path.exists(js):
                    r = run([a.shutterscope, "tamper", clip, "--weights", a.weights, "--quiet", "--json", js] + flags)
                    if not os.path.exists(js):
                        sys.exit("tamper wrote no JSON for %s (exit %d): %s" % (clip, r.returncode, r.stderr.strip()))
                # The segments are always recomputed from the measured per-pair
                # records (tamper --track: seconds), so a change to the
                # segmentation is scored without measuring again.
                tj = js[:-len(".json")] + ".track.json"
                run([a.shutterscope, "tamper", "--track", js, "--quiet", "--json", tj] +
                    (["--alpha-only"] if a.alpha_only else []))
                if not os.path.exists(tj):
                    sys.exit("tamper --track wrote no JSON for %s" % js)
                rep = json.load(open(tj))
                row[mode] = score(truth, rep)
                row[mode]["segments"] = [(s["first_frame"], s["last_frame"], s["kind"], s["factor"])
                                         for s in rep.get("segments", [])]
            rows.append(row)
            print("%-12s a=%.2f %s" % (row["clip"], alpha, "  ".join(
                "%s: %s" % (m, row[m]["verdict"]) + ("" if kind == "control" else " IoU %.2f%s" % (
                    row[m]["iou"], "" if row[m]["kind_right"] else " (kind wrong)")) for m, _ in modes)),
                  file=sys.stderr, flush=True)
    lines = ["| kind | clips | " + " | ".join(
        "%s: flagged | %s: IoU >= 0.7 | %s: right kind" % (m, m, m) for m, _ in modes) + " |",
        "| --- | --- | " + " | ".join("--- | --- | ---" for _ in modes) + " |"]
    summary = {}
    for kind in a.kinds.split(","):
        rs = [r for r in rows if r["kind"] == kind]
        if not rs:
            continue
        cells = []
        for m, _ in modes:
            flagged = sum(r[m]["suspicious"] for r in rs)
            if kind == "control":
                cells += ["%d of %d (false alarms)" % (flagged, len(rs)), "-", "-"]
                summary[(kind, m)] = {"false_alarms": flagged, "clips": len(rs)}
            else:
                good = sum(r[m]["iou"] >= 0.7 for r in rs)
                right = sum(r[m]["kind_right"] and r[m]["iou"] >= 0.7 for r in rs)
                cells += ["%d of %d" % (flagged, len(rs)), "%d of %d" % (good, len(rs)), "%d of %d" % (right, len(rs))]
                summary[(kind, m)] = {"flagged": flagged, "iou_ok": good, "kind_right": right, "clips": len(rs)}
        lines.append("| %s | %d | %s |" % (kind, len(rs), " | ".join(cells)))
    for m, _ in modes:
        tam = [r for r in rows if r["kind"] != "control"]
        if tam:
            lines.append("")
            lines.append("%s: IoU >= 0.7 on %d of %d tampered clips; false alarms on %d of %d controls" % (
                m, sum(r[m]["iou"] >= 0.7 for r in tam), len(tam),
                sum(r[m]["suspicious"] for r in rows if r["kind"] == "control"),
                sum(1 for r in rows if r["kind"] == "control")))
    text = "\n".join(lines)
    print(text)
    if a.markdown:
        open(a.markdown, "w").write(text + "\n")
    if a.json:
        json.dump({"rows": rows}, open(a.json, "w"), indent=1)


if __name__ == "__main__":
    main()
