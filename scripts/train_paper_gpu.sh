#!/usr/bin/env bash
# Paper mode with real training: the full-width Gong net (widths 96, 256,
# 512, 512, 1024, as in Gong et al.) trained on a GPU machine, in runs of at
# most 9 minutes that resume from the checkpoint (weights-tools/blurnet/train.py
# writes it atomically every --ckpt-every seconds and on SIGTERM).
# The product and CI never need this; run it only where a GPU is lent.
#
#   bash scripts/train_paper_gpu.sh stage      # here: copy the training photos into .gpu-photos/ (git-ignored)
#   bash scripts/train_paper_gpu.sh run        # there: one <= 9 min run (resumes), then exports .gpu-train/blurnet-full.h5
#   bash scripts/train_paper_gpu.sh export     # there or here: the latest validated checkpoint as HDF5
#
# With the device tool: carry .gpu-photos and .gpu-train, command
#   bash scripts/train_paper_gpu.sh run
# and copy .gpu-train/ back from $OUT (the script copies it there when OUT is set).
# The GPU machine has PyTorch 2.x, opencv-python-headless and h5py, no internet.
set -euo pipefail
cd "$(dirname "$0")/.."
PHOTOS=.gpu-photos
TRAIN=.gpu-train
MINUTES=${MINUTES:-9}
case "${1:-}" in
  stage)
    SHARED=${SHARED:-../shared}
    mkdir -p "$PHOTOS/data/images"
    # Training photos only: bsds500-test stays held out (validation).
    for d in bsds500-train kodak24 bsds500-test; do cp -r "$SHARED/data/images/$d" "$PHOTOS/data/images/"; done
    grep -qx "/$PHOTOS/" .git/info/exclude 2>/dev/null || echo "/$PHOTOS/" >> .git/info/exclude
    grep -qx "/$TRAIN/" .git/info/exclude 2>/dev/null || echo "/$TRAIN/" >> .git/info/exclude
    du -sh "$PHOTOS"
    ;;
  run)
    [ -d "$PHOTOS/data/images/bsds500-train" ] || { echo "train_paper_gpu: $PHOTOS is not staged" >&2; exit 3; }
    mkdir -p "$TRAIN"
    python3 -c 'import torch, sys; sys.exit(0 if torch.cuda.is_available() else "train_paper_gpu: no CUDA device")'
    # SIGTERM at the limit: train.py checkpoints and exits; the next run resumes.
    SHUTTERSCOPE_SHARED=$PHOTOS timeout -s TERM "$((MINUTES * 60 - 30))" \
      python3 weights-tools/blurnet/train.py --out "$TRAIN" --widths 96,256,512,512,1024 --batch 16 \
        --soft-prob 0.2 --ckpt-every 120 --val-every 400 --threads 8 || [ $? -eq 124 ]
    "$0" export
    if [ -n "${OUT:-}" ]; then cp -r "$TRAIN" "$OUT/"; fi
    ;;
  export)
    ck="$TRAIN/last-validated.pt"
    [ -f "$ck" ] || { echo "train_paper_gpu: no $ck yet" >&2; exit 3; }
    python3 weights-tools/blurnet/convert_ckpt.py "$ck" "$TRAIN/blurnet-full.h5"
    ;;
  *)
    sed -n '2,17p' "$0"
    exit 2
    ;;
esac
