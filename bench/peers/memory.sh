#!/usr/bin/env bash
# Memory figures: peak RSS of `shutterscope flow` (GNU time -v, "Maximum
# resident set size") for RAFT-small and RAFT-large, all-pairs and alternate
# correlation, at 640x480, 1280x720 and 1920x1080, plus the arena the model
# planned for that size and mode (from bench/peers/ss_raft_time with 0 timed
# repetitions), as a markdown table. Weights: the committed random fixtures
# (real architecture; memory does not depend on the values). Input frames are
# made with OpenCV: a smooth texture and the same texture shifted by (3, 2) px.
#
#   bench/peers/memory.sh [SIZES] [CONFIGS]
#     SIZES   default "640x480 1280x720 1920x1080" (WxH)
#     CONFIGS default "small:all-pairs small:alternate large:all-pairs large:alternate"
#             (corr is all-pairs, alternate or auto, as for `shutterscope flow --corr`)
#   Environment: SS_BUILD (default build-peer; needs its shutterscope binary and
#   static libraries), PEERS_CACHE (default $SS_BUILD/cache/peers), OMP_NUM_THREADS
#   (default 2).
#
# Benchmark tooling only; not part of the test suite.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
build="${SS_BUILD:-$root/build-peer}"
cache="${PEERS_CACHE:-$build/cache/peers}"
sizes="${1:-640x480 1280x720 1920x1080}"
configs="${2:-small:all-pairs small:alternate large:all-pairs large:alternate}"
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-2}"
export OMP_WAIT_POLICY="${OMP_WAIT_POLICY:-passive}"
cli="$build/shutterscope"
[[ -x "$cli" ]] || { echo "memory.sh: $cli missing; build first" >&2; exit 1; }
driver="$("$here/build_driver.sh" "$build" "$cache")"
work="$cache/memory"
mkdir -p "$work"

echo "# memory: $(date -u '+%Y-%m-%d %H:%M') UTC, OMP_NUM_THREADS=$OMP_NUM_THREADS, load $(cut -d' ' -f1-3 /proc/loadavg)"
echo
echo "| model | corr | size (WxH) | peak RSS [MiB] | arena [MiB] | RSS - arena [MiB] | wall [s] |"
echo "| --- | --- | --- | --- | --- | --- | --- |"
for size in $sizes; do
  W="${size%x*}"
  H="${size#*x}"
  a="$work/a_$size.png"
  b="$work/b_$size.png"
  if [[ ! -f "$a" || ! -f "$b" ]]; then
    /usr/bin/python3 - "$W" "$H" "$a" "$b" <<'EOF'
import sys
import cv2
import numpy as np
w, h = int(sys.argv[1]), int(sys.argv[2])
def tex(dx, dy):
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    X, Y = x - dx, y - dy
    img = np.stack([128 + 60 * np.sin(0.07 * X + 0.5 * c) * np.cos(0.05 * Y) + 40 * np.sin(0.013 * X * Y / 50)
                    for c in range(3)], axis=-1)
    return np.clip(img, 0, 255).astype(np.uint8)
cv2.imwrite(sys.argv[3], tex(0, 0))
cv2.imwrite(sys.argv[4], tex(3, 2))
EOF
  fi
  for cfg in $configs; do
    variant="${cfg%%:*}"
    corr="${cfg#*:}"
    weights="$root/tests/data/raft_${variant}_random_weights.h5"
    log="$work/time_${variant}_${corr}_$size.txt"
    if ! /usr/bin/time -v "$cli" flow "$a" "$b" -o "$work/out.flo" --weights "$weights" --corr "$corr" \
        > "$log.out" 2> "$log"; then
      echo "| raft-$variant | $corr | $size | failed: $(tail -1 "$log") | | | |"
      continue
    fi
    rss_kib="$(awk -F': ' '/Maximum resident set size/ {print $2}' "$log")"
    wall="$(awk -F': ' '/Elapsed \(wall clock\)/ {print $2}' "$log")"
    case "$corr" in all-pairs) dcorr=allpairs ;; alternate) dcorr=alternate ;; *) dcorr=auto ;; esac
    # The driver reports the arena and what Auto resolved to.
    info="$("$driver" "$weights" "$H" "$W" 12 "$OMP_NUM_THREADS" 0 "$dcorr" |
            /usr/bin/python3 -c 'import json,sys; d=json.loads(sys.stdin.read()); print(d["arena_mib"], d["corr"])')"
    /usr/bin/python3 -c "import sys; r=int(sys.argv[1])/1024; a=float(sys.argv[2]); c=sys.argv[4] if sys.argv[4] != 'auto' else 'auto (%s)' % sys.argv[7]; print('| raft-%s | %s | %s | %.0f | %.0f | %.0f | %s |' % (sys.argv[3], c, sys.argv[5], r, a, r-a, sys.argv[6]))" \
      "$rss_kib" ${info% *} "$variant" "$corr" "$size" "$wall" ${info#* }
  done
done
