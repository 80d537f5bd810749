#!/usr/bin/env bash
# Fails when a layer includes a header of a layer above it. The layers,
# bottom up: core <- kernels <- nn <- models <- estimator <- estimator/cli.
# A file in one of them may include only its own layer's headers and those
# below; tests/, bench/ and the tools above everything may include any.
#   usage: check_layers.sh [REPO_ROOT]
set -euo pipefail
root=${1:-$(cd "$(dirname "$0")/.." && pwd)}
layers=(core kernels nn models estimator)
status=0
for i in "${!layers[@]}"; do
  layer=${layers[$i]}
  above=("${layers[@]:$((i + 1))}")
  [ ${#above[@]} -eq 0 ] && continue
  pattern="^[[:space:]]*#[[:space:]]*include[[:space:]]*\"($(IFS='|'; echo "${above[*]}"))/"
  while IFS= read -r hit; do
    [ -z "$hit" ] && continue
    echo "layer violation: ${hit#"$root"/} (${layer}/ may include only: ${layers[*]:0:$((i + 1))})"
    status=1
  done < <(grep -rnE --include='*.h' --include='*.cpp' "$pattern" "$root/$layer" || true)
done
# The CLI sits on top of the estimator: nothing else includes it.
while IFS= read -r hit; do
  [ -z "$hit" ] && continue
  case "$hit" in "$root"/estimator/cli/*) continue ;; esac
  echo "layer violation: ${hit#"$root"/} (only estimator/cli/ may include the CLI)"
  status=1
done < <(grep -rnE --include='*.h' --include='*.cpp' '^[[:space:]]*#[[:space:]]*include[[:space:]]*"estimator/cli/' \
           "$root/core" "$root/kernels" "$root/nn" "$root/models" "$root/estimator" || true)
[ $status -eq 0 ] && echo "layers: every include points down (${layers[*]}, then estimator/cli)"
exit $status
