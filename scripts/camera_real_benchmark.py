#!/usr/bin/env python3
"""camera_real_benchmark.py [--clips N] [--seed S] [--cache DIR] [--markdown OUT] [--json OUT] [-- ESTIMATE_ARGS...]

The camera-real benchmark: a seeded set of `shutterscope synth` clips from
the held-out photos (../shared/data/images/bsds500-test: testing only, never
tuned on) with what phones and action cameras do to a clip:
  * motion: a pan, hand-held shake on half the clips (the blur follows the
    curved path), a vehicle-like zoom or a rotation on some, 0-2 moving objects;
  * rolling shutter (readout 0.3-1 frame) on half, frame rates 24-120;
  * alpha across 0.03-1.0 (0.03, 0.06, 0.12, 0.18, 0.25, 0.5, 0.75, 1.0);
  * dim (full well 300-1000 e-, read noise 3-6 e-) or bright (4000-10000 e-,
    1-3 e-), a tone curve, in-camera denoise and sharpening;
  * H.264 or H.265 at CRF 18-32, yuv420p, on 5 of 6 clips; the rest lossless PNG.
Each factor is balanced over the set and shuffled independently (seeded).

Then `shutterscope estimate --json` on every clip, scored against the truth's
mean blur path (ground_truth blur_path_px_mean): clips with >= 1.5 px true
blur give MAE of alpha over those with an estimate (n estimated / n), and the
95% interval's coverage; clips with less blur count whether the
"insufficient blur" upper bound holds (or the estimate is within 0.02).
Tables per alpha and per condition. Clips and results are cached in --cache
(default /tmp/ss-camera-real/seed-S), so an interrupted run resumes;
--available scores only the clips done so far.
"""
import argparse
import json
import math
import os
import random
import subprocess
import sys
import time

ALPHAS = [0.03, 0.06, 0.12, 0.18, 0.25, 0.5, 0.75, 1.0]
FPS = [24, 25, 30, 50, 60, 120]


def balanced(rng, n, values):
    out = [values[i % len(values)] for i in range(n)]
    rng.shuffle(out)
    return out


def draw_clips(n, seed):
    """The clip specs: each factor balanced over the set, shuffled on its own."""
    rng = random.Random(seed)
    alpha = balanced(rng, n, ALPHAS)
    fps = balanced(rng, n, FPS)
    hand = balanced(rng, n, [True, False])
    rolling = balanced(rng, n, [True, False])
    dim = balanced(rng, n, [True, False])
    enc = balanced(rng, n, ["h264", "h265", "h264", "h265", "h264", "lossless"])
    motion = balanced(rng, n, ["pan", "pan", "vehicle", "rotation"])
    specs = []
    for i in range(n):
        r = random.Random(seed * 1000 + i)
        speed, ang = r.uniform(3, 20), r.uniform(0, 2 * math.pi)
        s = {"i": i, "seed": seed * 1000 + i, "alpha": alpha[i], "fps": fps[i], "hand_held": hand[i],
             "rolling": r.uniform(0.3, 1.0) if rolling[i] else 0.0, "dim": dim[i], "codec": enc[i],
             "crf": r.randint(18, 32), "motion": motion[i],
             "pan_x": round(speed * math.cos(ang), 2), "pan_y": round(speed * math.sin(ang), 2),
             "shake": round(r.uniform(2, 8), 2) if hand[i] else 0.0,
             "zoom": round(r.uniform(0.005, 0.02), 4) if motion[i] == "vehicle" else 0.0,
             "rotation": round(r.uniform(0.2, 1.0), 3) if motion[i] == "rotation" else 0.0,
             "objects": r.randint(0, 2),
             "full_well": round(r.uniform(300, 1000) if dim[i] else r.uniform(4000, 10000)),
             "read_noise": round(r.uniform(3, 6) if dim[i] else r.uniform(1, 3), 2),
             "tone": r.choice(["srgb", "filmic"]),
             "denoise": round(r.uniform(0.3, 0.8) if dim[i] else r.uniform(0, 0.3), 2),
             "sharpen": round(r.uniform(0.2, 1.0), 2)}
        specs.append(s)
    return specs


def render(ss, s, photos, out, size, frames):
    cmd = [ss, "synth", out, "--source", photos, "--width", str(size[0]), "--height", str(size[1]),
           "--frames", str(frames), "--fps", str(s["fps"]), "--alpha", str(s["alpha"]), "--seed", str(s["seed"]),
           "--pan-x", str(s["pan_x"]), "--pan-y", str(s["pan_y"]), "--shake", str(s["shake"]),
           "--rolling-shutter", "%.3f" % s["rolling"], "--zoom", str(s["zoom"]), "--rotation", str(s["rotation"]),
           "--objects", str(s["objects"]), "--full-well", str(s["full_well"]), "--read-noise", str(s["read_noise"]),
           "--tone", s["tone"], "--denoise", str(s["denoise"]), "--sharpen", str(s["sharpen"]),
           "--mirror-photo", "--quiet"]
    if s["codec"] != "lossless":
        cmd += ["--codec", s["codec"], "--crf", str(s["crf"])]
    subprocess.run(cmd, check=True)


def estimate(ss, clip, fps, result, extra):
    cmd = [ss, "estimate", clip, "--fps", str(fps), "--quiet", "--json", result] + extra
    r = subprocess.run(cmd, capture_output=True, text=True)
    # 0: an estimate; 6: insufficient blur / no estimate; 8: blur and motion disagree.
    if r.returncode not in (0, 6, 8):
        sys.exit("camera_real_benchmark: %s failed (exit %d): %s" % (clip, r.returncode, r.stderr.strip()))
    res = json.load(open(result)) if os.path.exists(result) else {}
    return r.returncode, res


def score(rows, key):
    """One table: rows grouped by key(row)."""
    groups = {}
    for r in rows:
        groups.setdefault(key(r), []).append(r)
    lines = ["| subset | clips | blur >= 1.5 px: MAE (estimated/clips) | mean rel. error | declined | "
             "interval coverage | blur < 1.5 px: bound holds |", "|---|---|---|---|---|---|---|"]
    for g in sorted(groups, key=lambda k: (isinstance(k, str), k)) + ["all"]:
        sel = rows if g == "all" else groups[g]
        big = [r for r in sel if r["blur_px"] >= 1.5]
        low = [r for r in sel if r["blur_px"] < 1.5]
        est = [r for r in big if r["estimate"] is not None]
        mae = "%.4f" % (sum(abs(r["estimate"] - r["alpha"]) for r in est) / len(est)) if est else "-"
        rel = "%.2f" % (sum(abs(r["estimate"] - r["alpha"]) / r["alpha"] for r in est) / len(est)) if est else "-"
        cov = [r for r in est if r["interval"]]
        inside = sum(1 for r in cov if r["interval"][0] <= r["alpha"] <= r["interval"][1])
        right = sum(1 for r in low if (r["estimate"] is not None and abs(r["estimate"] - r["alpha"]) <= 0.02) or
                    (r["bound"] is not None and r["alpha"] < r["bound"]))
        lines.append("| %s | %d | %s (%d/%d) | %s | %d | %s | %s |" % (
            "**all**" if g == "all" else g, len(sel), mae, len(est), len(big), rel, len(big) - len(est),
            ("%d/%d" % (inside, len(cov))) if cov else "-", ("%d/%d" % (right, len(low))) if low else "-"))
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(usage=__doc__)
    ap.add_argument("--shutterscope", default="build/shutterscope")
    ap.add_argument("--photos", default="../shared/data/images/bsds500-test")
    ap.add_argument("--weights", help="RAFT weights for estimate (default: its search order)")
    ap.add_argument("--clips", type=int, default=48)
    ap.add_argument("--seed", type=int, default=2027)
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--cache")
    ap.add_argument("--markdown")
    ap.add_argument("--json")
    ap.add_argument("--available", action="store_true",
                    help="render and estimate nothing: score the clips the cache already has results for")
    argv = sys.argv[1:]
    extra = argv[argv.index("--") + 1:] if "--" in argv else []
    a = ap.parse_args(argv[:argv.index("--")] if "--" in argv else argv)
    if a.weights:
        extra = ["--weights", a.weights] + extra
    size = tuple(int(v) for v in a.size.split("x"))
    cache = a.cache or "/tmp/ss-camera-real/seed-%d" % a.seed
    os.makedirs(cache, exist_ok=True)
    rows, t0 = [], time.time()
    for s in draw_clips(a.clips, a.seed):
        name = "clip_%03d" % s["i"]
        clip = os.path.join(cache, name + ("" if s["codec"] == "lossless" else ".mp4"))
        truth_path = os.path.join(clip, "ground_truth.json") if s["codec"] == "lossless" else clip[:-4] + ".json"
        result = os.path.join(cache, name + ".estimate.json")
        if a.available and not os.path.exists(result + ".done"):
            continue
        if not os.path.exists(truth_path):
            render(a.shutterscope, s, a.photos, clip, size, a.frames)
        truth = json.load(open(truth_path))
        if os.path.exists(result + ".done"):
            res = json.load(open(result)) if os.path.exists(result) else {}
            code = int(open(result + ".done").read())
        else:
            code, res = estimate(a.shutterscope, clip, truth["fps"], result, extra)
            open(result + ".done", "w").write(str(code))
        row = dict(s, clip=name, blur_px=truth["blur_path_px_mean"], exit=code,
                   verdict=res.get("verdict", "no estimate"), estimate=res.get("alpha"),
                   interval=res.get("interval", {}).get("alpha"), bound=res.get("alpha_upper_bound"))
        rows.append(row)
        print("%d/%d %s a=%.3f fps=%d blur=%.1fpx %s: %s" % (
            s["i"] + 1, a.clips, name, s["alpha"], s["fps"], row["blur_px"], s["codec"],
            ("%.4f" % row["estimate"]) if row["estimate"] is not None else
            row["verdict"] + (" < %.4f" % row["bound"] if row["bound"] else "")), file=sys.stderr, flush=True)
    tables = [("Per alpha", lambda r: "%.2f" % r["alpha"]),
              ("Dim against bright", lambda r: "dim" if r["dim"] else "bright"),
              ("Compressed against not", lambda r: "lossless" if r["codec"] == "lossless" else r["codec"]),
              ("Rolling shutter against global", lambda r: "rolling" if r["rolling"] > 0 else "global"),
              ("Hand-held against steady", lambda r: "hand-held" if r["hand_held"] else "steady"),
              ("Motion", lambda r: r["motion"]),
              ("Frame rate", lambda r: r["fps"])]
    text = "\n\n".join("%s:\n\n%s" % (title, score(rows, key)) for title, key in tables)
    verdicts = {}
    for r in rows:
        verdicts[r["verdict"]] = verdicts.get(r["verdict"], 0) + 1
    text += "\n\nVerdicts: %s. %d clips, %.0f s." % (
        ", ".join("%s %d" % kv for kv in sorted(verdicts.items())), len(rows), time.time() - t0)
    print(text)
    if a.markdown:
        open(a.markdown, "w").write(text + "\n")
    if a.json:
        json.dump({"rows": rows, "seed": a.seed, "args": extra}, open(a.json, "w"), indent=1)


if __name__ == "__main__":
    main()
