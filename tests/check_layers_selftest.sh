#!/usr/bin/env bash
# The layer check must fail on a forbidden include: on a copy of the real
# layer folders, plant one violation per rule and expect check_layers.sh to
# exit 1 and name the planted file; the unplanted copy must pass.
#   usage: check_layers_selftest.sh REPO_ROOT
set -euo pipefail
root=${1:?usage: check_layers_selftest.sh REPO_ROOT}
check="$root/tests/check_layers.sh"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
fresh_copy() {
  rm -rf "$work/tree"
  mkdir -p "$work/tree"
  for d in core kernels nn models estimator; do cp -r "$root/$d" "$work/tree/$d"; done
}
fresh_copy
if ! out=$(bash "$check" "$work/tree"); then
  echo "FAIL: the unplanted copy of the tree already fails: $out"
  exit 1
fi
failures=0
# file-to-plant-in | the include planted
plants=(
  "core/error.h|kernels/isa.h"
  "kernels/conv2d.cpp|nn/tensor.h"
  "kernels/sampling.cpp|models/raft.h"
  "nn/layers.cpp|models/interfaces.h"
  "nn/arena.h|estimator/method/method.h"
  "models/raft.cpp|estimator/input/io.h"
  "estimator/method/method.cpp|estimator/cli/cli.h"
)
for p in "${plants[@]}"; do
  file=${p%%|*}
  inc=${p#*|}
  fresh_copy
  printf '#include "%s"\n' "$inc" >> "$work/tree/$file"
  if out=$(bash "$check" "$work/tree"); then
    echo "FAIL: '#include \"$inc\"' in $file was not caught"
    failures=$((failures + 1))
  elif ! grep -q "$file" <<<"$out"; then
    echo "FAIL: '#include \"$inc\"' in $file failed the check without naming the file: $out"
    failures=$((failures + 1))
  else
    echo "caught: $file includes $inc"
  fi
done
[ $failures -eq 0 ] && echo "layer check: all ${#plants[@]} planted violations caught, the real tree passes"
exit $failures
