#!/usr/bin/env bash
# GNU parallel on one machine: SHARDS shard processes at once, each with its
# own records file. Rerun the same command after a crash: --resume skips
# what is recorded. docs/SCALING.md; tests/test_batch.cpp runs this file.
#   MANIFEST=clips.csv OUT=records SHARDS=4 THREADS=2 bash docs/scaling/parallel.sh [batch options...]
set -euo pipefail
: "${MANIFEST:?set MANIFEST to the manifest (CSV or JSONL)}" "${OUT:?set OUT to a folder for the records}"
SHARDS=${SHARDS:-$(nproc)}
THREADS=${THREADS:-1}   # per clip: SHARDS x THREADS about the cores
mkdir -p "$OUT"
parallel --line-buffer shutterscope batch "$MANIFEST" --shard {}/"$SHARDS" -o "$OUT"/records.{}.jsonl \
  --resume --threads "$THREADS" "$@" ::: $(seq 0 $((SHARDS - 1)))
