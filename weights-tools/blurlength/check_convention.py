"""Checks that 'a blur of L px' means the same thing to every renderer:
a box PSF of support L (a point moving at constant speed over L px during
the exposure), measured against an independent renderer without any
interpolation: a photo at 4x the test resolution is blurred by a box of 4L
of its pixels (integer shifts, 0.25 px steps, fractional end weights;
render.box_blur_exact) and area-averaged 4x down, as a sensor integrates.
The renderer under test starts from the same photo area-averaged 4x down
(the 'sharp' frame) and applies its own sub-pixel motion.

For each renderer and each L it finds the length L' whose box best explains
the renderer's output (least squares over L' in steps of 0.02 px) and fails
when |L' - L| > TOLERANCE:
  * the training renderer (render.py: midpoint sub-frames, < 0.5 px apart);
  * the C++ clip renderer (`shutterscope synth --no-noise`, which the
    benchmark clips use): frame 0 of a pan at v px/frame exposed alpha is
    compared with the sharp frame shifted to mid-exposure (v alpha / 2 px,
    an integer here) and boxed.

  /usr/bin/python3 weights-tools/blurlength/check_convention.py [SHUTTERSCOPE_BINARY]
Exit 0 when every renderer agrees, 1 otherwise (one line per case), 77 (skip)
when ../shared's photos are absent.
"""
import json
import os
import subprocess
import sys
import tempfile

import cv2
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import render  # noqa: E402
import synth  # noqa: E402

TOLERANCE = 0.1  # px, for L >= 2
TOLERANCE_1PX = 0.2  # at L = 1 the band-limited shifts read 0.18 px short (measured; RESULTS.md)
# The C++ clip renderer samples its (upscaled) photo bilinearly: its 4 px
# blur reads 0.16 px short of a box (measured; RESULTS.md says what that does
# to the benchmark). Checked, with this wider tolerance, so it cannot drift.
TOLERANCE_CPP = 0.2
CHECK_SIDE = 72  # px of the test frame (the 4x scene is 288 px: BSDS photos are 481x321)


def best_length(out, hr, L, margin, factor=4):
    """The L' in L +- 0.6 (0.02 steps) whose exact box explains `out` best;
    hr is the scene at `factor` x the resolution of out."""
    cands = np.arange(max(0.0, L - 0.6), L + 0.6001, 0.02)
    m = margin
    errs = [np.mean((render.area_down(render.box_blur_exact(hr, factor * c), factor)[m:-m, m:-m] - out[m:-m, m:-m])
                    ** 2) for c in cands]
    return float(cands[int(np.argmin(errs))])


def hr_photos(n):
    """Linear-light photos at native resolution: the 4x 'scene'."""
    return synth.load_images("train", limit=n)


def training_renderer(imgs):
    rows = []
    rng = np.random.default_rng(11)
    P = CHECK_SIDE
    for k, L in enumerate((1.0, 2.0, 4.0, 8.0, 12.0, 16.0)):
        img = imgs[k % len(imgs)]
        y0, x0 = int(rng.integers(0, img.shape[0] - 4 * P)), int(rng.integers(0, img.shape[1] - 4 * P))
        hr = np.ascontiguousarray(img[y0:y0 + 4 * P, x0:x0 + 4 * P])
        sharp = render.area_down(hr, 4)
        # The training renderer's own step: sub-frame shifts of the sharp frame.
        n = render.subframes(L)
        ts = (np.arange(n) + 0.5) / n - 0.5
        out = 0
        for t in ts:
            M = np.array([[1, 0, -t * L], [0, 1, 0]], np.float64)
            out = out + cv2.warpAffine(sharp, M, (P, P), flags=render.INTERP | cv2.WARP_INVERSE_MAP,
                                       borderMode=cv2.BORDER_REFLECT101)
        out = out / n
        rows.append(("training renderer", L, best_length(out, hr, L, int(L) + 8)))
    return rows


def cpp_renderer(binary, photo):
    rows = []
    with tempfile.TemporaryDirectory() as d:
        def clip(name, v, alpha):
            out = os.path.join(d, name)
            subprocess.run([binary, "synth", out, "--source", photo, "--width", "640", "--height", "480",
                            "--frames", "2", "--fps", "15", "--alpha", str(alpha), "--pan-x", str(v), "--pan-y", "0",
                            "--objects", "0", "--no-noise", "--quiet"], check=True)
            f = cv2.imread(os.path.join(out, "frame_00000.png"), cv2.IMREAD_COLOR)[:, :, ::-1]
            return synth.srgb_to_linear(f.astype(np.float32) / 255.0)
        for v, alpha in ((16, 0.25), (16, 0.5), (24, 0.5), (32, 0.5)):
            L = v * alpha
            blurred = clip("a%g_%g" % (v, alpha), v, alpha)
            sharp = clip("s%g" % v, v, 1e-4)
            s = int(round(v * alpha / 2))  # content moves +x: at mid-exposure it sits s px to the right
            sharp_mid = np.roll(sharp, s, axis=1)
            # No 4x scene here: the box is applied to the synth's own sharp frame.
            rows.append(("C++ synth", L, best_length(blurred, sharp_mid, L, int(L) + s + 6, factor=1)))
    return rows


def main():
    try:
        synth.load_images("val", limit=1)
    except RuntimeError as e:  # no ../shared photos: nothing to check against
        print("skipped: %s" % e)
        sys.exit(77)
    imgs = [i for i in hr_photos(40) if min(i.shape[:2]) >= 4 * CHECK_SIDE]
    rows = training_renderer(imgs)
    binary = sys.argv[1] if len(sys.argv) > 1 else None
    if binary:
        photo = synth.image_paths("val")[0]
        rows += cpp_renderer(binary, photo)
    bad = 0
    for name, L, got in rows:
        tol = TOLERANCE_CPP if name.startswith("C++") else (TOLERANCE if L >= 2 else TOLERANCE_1PX)
        ok = abs(got - L) <= tol
        bad += not ok
        print("%-18s L = %5.2f px  best box %5.2f px  (%+.2f)  %s" % (name, L, got, got - L, "ok" if ok else "MISMATCH"))
    print(json.dumps({"cases": len(rows), "mismatches": bad, "tolerance_px": TOLERANCE, "tolerance_1px": TOLERANCE_1PX}))
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
