#!/usr/bin/env bash
# The whole pipeline on a fresh machine: build, get the RAFT weights, make a
# synthetic clip with a known shutter angle (alpha = 0.24, i.e. 86.4 deg) from
# a real photo (a held-out BSDS500 test image from ../shared, which the blur
# model never saw in training), then measure it with the default blur source
# (flow-guided) and print the true and the estimated value side by side.
#
#   bash scripts/demo.sh            # outputs in ./demo-out
#   DEMO_OUT=/tmp/d bash scripts/demo.sh
#
# The clip is 320x240, 8 frames (7 pairs), a camera pan of 20.6 px per frame
# (4.9 px of blur at alpha 0.24) and one moving object; the estimate itself
# takes a few seconds on 2 cores once built. Pictures of the result land in
# $DEMO_OUT/viz. (With less motion the blur-length model reads short: at
# 12.4 px per frame, 3 px of blur, the same clip gives 0.200; docs/RESULTS.md.)
set -euo pipefail
cd "$(dirname "$0")/.."

OUT=${DEMO_OUT:-demo-out}
BUILD_DIR=${SHUTTERSCOPE_BUILD_DIR:-build}
ALPHA=0.24
THREADS=${DEMO_THREADS:-$(nproc)}

echo "== 1/4 build (scripts/setup.sh)"
bash scripts/setup.sh
echo "== 2/4 weights (scripts/get-weights.sh)"
bash scripts/get-weights.sh --only raft-small.h5
if [ ! -f weights/blurlength.h5 ] && [ -z "${DEMO_BLUR_WEIGHTS:-}" ]; then
  echo "demo: error: weights/blurlength.h5 (the blur-length model) is missing; set DEMO_BLUR_WEIGHTS=FILE.h5" >&2
  exit 1
fi
PHOTO=${DEMO_PHOTO:-${SHARED:-../shared}/data/images/bsds500-test/100007.jpg}
if [ ! -f "$PHOTO" ]; then
  echo "demo: error: the demo photo $PHOTO is missing (set DEMO_PHOTO=FILE, or put the shared data at ../shared)" >&2
  exit 1
fi
BLUR_ARGS=()
[ -n "${DEMO_BLUR_WEIGHTS:-}" ] && BLUR_ARGS=(--blur-weights "$DEMO_BLUR_WEIGHTS")

SS="$BUILD_DIR/shutterscope"
mkdir -p "$OUT"
echo "== 3/4 synthetic clip with alpha = $ALPHA from $PHOTO"
rm -rf "$OUT/clip"
"$SS" synth "$OUT/clip" --source "$PHOTO" --width 320 --height 240 --frames 8 --fps 15 --alpha "$ALPHA" \
  --pan-x 20 --pan-y 5 --objects 1 --object-speed 6 --seed 3
echo "== 4/4 estimate"
start=$(date +%s)
rc=0
"$SS" estimate "$OUT/clip" --fps 15 --threads "$THREADS" "${BLUR_ARGS[@]}" \
  --json "$OUT/result.json" --csv "$OUT/frames.csv" --viz "$OUT/viz" || rc=$?
end=$(date +%s)

first_alpha() { sed -n 's/^  "alpha": \([0-9.eE+-]*\),\{0,1\}$/\1/p' "$1" | head -1; }
true_alpha=$(first_alpha "$OUT/clip/ground_truth.json")
if [ "$rc" -ne 0 ]; then
  # Exit 6 is "no estimate": the networks found no pixel that passes the method's tests.
  echo
  echo "true      alpha $true_alpha"
  echo "estimated: none (shutterscope estimate exited with $rc, see its message above)"
  exit "$rc"
fi
est_alpha=$(first_alpha "$OUT/result.json")
echo
awk -v t="$true_alpha" -v e="$est_alpha" -v s="$((end - start))" 'BEGIN {
  printf "true      alpha %.4f  shutter angle %6.1f deg  exposure 1/%.0f s at 15 fps\n", t, 360 * t, 15 / t;
  printf "estimated alpha %.4f  shutter angle %6.1f deg  exposure 1/%.0f s  (error %+.4f, %d s)\n", e, 360 * e, 15 / e, e - t, s;
}'
echo "pictures: $OUT/viz/*.png, per-frame table: $OUT/frames.csv, full result: $OUT/result.json"
