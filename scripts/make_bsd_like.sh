#!/usr/bin/env bash
# A synthetic stand-in for the Beam-Splitter Dataset (Zhong et al., ECCV 2020):
# 640x480 clips at 15 fps with the six BSD exposures (1/2/3 ms sharp and
# 8/16/24 ms blurred frames: alpha 0.015, 0.03, 0.045, 0.12, 0.24, 0.36), each
# clip rendered from a different photo of ../shared/data/images with seeded
# random camera pan and moving objects. Then `shutterscope eval` prints the
# paper's Table 2 layout for it.
#
#   bash scripts/make_bsd_like.sh [OUT_DIR]      (default: build/cache/bsd_like)
# Environment: CLIPS (per alpha, default 10), FRAMES (per clip, default 6),
#   FORMAT (png: a frame folder per clip, the default; mp4: H.264 video + JSON),
#   SHARED (default ../shared), BUILD_DIR (default build), EVAL=0 to only generate,
#   EVAL_ARGS (extra arguments for eval, e.g. "--blur-weights FILE --max-frames 3", or
#   "--blur-oracle": exact blur from the ground truth, to measure RAFT + method alone).
# The clips are derived from ../shared's photos: they live in the cache, never in git.
set -euo pipefail
cd "$(dirname "$0")/.."

BUILD_DIR=${BUILD_DIR:-build}
SS="$BUILD_DIR/shutterscope"
OUT=${1:-$BUILD_DIR/cache/bsd_like}
CLIPS=${CLIPS:-10}
FRAMES=${FRAMES:-6}
SHARED=${SHARED:-../shared}
PHOTOS="$SHARED/data/images"
[ -x "$SS" ] || { echo "make_bsd_like: $SS not built (run scripts/setup.sh)" >&2; exit 1; }
[ -d "$PHOTOS" ] || { echo "make_bsd_like: $PHOTOS is absent" >&2; exit 1; }

mkdir -p "$OUT"
# (label, alpha): the ms figure is the exposure at 15 fps, as in BSD's folder names.
SUBSETS="1ms:0.015 2ms:0.03 3ms:0.045 8ms:0.12 16ms:0.24 24ms:0.36"
for s in $SUBSETS; do
  label=${s%%:*}
  alpha=${s##*:}
  for i in $(seq 1 "$CLIPS"); do
    mkdir -p "$OUT/$label"
    clip="$OUT/$label/clip_$(printf %02d "$i")"
    [ -f "$clip/ground_truth.json" ] || [ -f "$clip.json" ] && continue
    [ "${FORMAT:-png}" = mp4 ] && clip="$clip.mp4"
    seed=$((1000 * ${label%ms} + i))
    # Seeded motion: pan 6..30 px/frame in a random direction, 0-2 objects, mild
    # zoom/rotation on every third clip; kodak and BSDS photos alternate.
    read -r px py nobj zoom rot src < <(awk -v s="$seed" -v sh="$PHOTOS" 'BEGIN {
      srand(s); sp = 6 + 24 * rand(); a = 6.2831853 * rand();
      z = (s % 3 == 0) ? 0.004 : 0; r = (s % 3 == 0) ? 0.3 : 0;
      d = (s % 2 == 0) ? sh "/kodak24" : sh "/bsds500-test";
      printf "%.2f %.2f %d %g %g %s\n", sp * cos(a), sp * sin(a), int(3 * rand()), z, r, d }')
    nice -n 10 "$SS" synth "$clip" --source "$src" --width 640 --height 480 --fps 15 --alpha "$alpha" \
      --frames "$FRAMES" --seed "$seed" --pan-x "$px" --pan-y "$py" --objects "$nobj" --zoom "$zoom" \
      --rotation "$rot" --subset "$label" --quiet
  done
done
# A PNG clip is a folder with ground_truth.json, an MP4 clip a clip_NN.mp4 beside its clip_NN.json.
echo "make_bsd_like: $(find "$OUT" \( -name ground_truth.json -o -name 'clip_*.mp4' \) | wc -l) clips in $OUT"
if [ "${EVAL:-1}" != 0 ]; then
  # shellcheck disable=SC2086
  nice -n 10 "$SS" eval "$OUT" --variants --cache "$OUT/.eval-cache" --csv "$OUT/table.csv" --json "$OUT/clips.json" ${EVAL_ARGS:-}
fi
