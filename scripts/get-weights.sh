#!/usr/bin/env bash
# Puts the RAFT weights into <repo>/weights/ as shutterscope HDF5 files.
#   1. ../shared/weights/raft-small.pth when present (sha256 checked against
#      ../shared/weights/SHA256SUMS) -> weights/raft-small.h5, skipped when up to date;
#   2. then, from the network, whatever is still missing: the authors' models.zip
#      (raft-large.h5 = raft-things, raft-sintel.h5, raft-kitti.h5, raft-chairs.h5)
#      and torchvision's checkpoints (raft-*-tv-*.h5).
# Fails only when raft-small.h5 (the default flow model) could not be obtained;
# anything else it could not get (e.g. no internet) is listed and skipped.
# Extra arguments go to weights-tools/fetch_weights.py (e.g. --offline,
# --only raft-small.h5,raft-large.h5, --shared DIR, --dest DIR).
set -uo pipefail
cd "$(dirname "$0")/.."

PY=""
for p in /usr/bin/python3 python3; do
  if command -v "$p" >/dev/null 2>&1 && "$p" -c 'import numpy, h5py' >/dev/null 2>&1; then PY=$p; break; fi
done
if [ -z "$PY" ]; then
  echo "get-weights: error: no python3 with numpy and h5py (Debian: apt-get install python3-numpy python3-h5py)" >&2
  exit 1
fi

DEST=weights
prev=""
for a in "$@"; do
  case "$a" in --dest=*) DEST=${a#--dest=} ;; esac
  [ "$prev" = "--dest" ] && DEST=$a
  prev=$a
done

"$PY" weights-tools/fetch_weights.py "$@"
rc=$?
if [ "$rc" -eq 2 ]; then exit 2; fi
if [ -f "$DEST/raft-small.h5" ]; then
  [ "$rc" -ne 0 ] && echo "get-weights: raft-small.h5 is ready; the targets listed above are missing and optional"
  exit 0
fi
echo "get-weights: error: $DEST/raft-small.h5 could not be obtained (see above)" >&2
exit 1
