#!/usr/bin/env bash
# Builds the repository's Dockerfile (docs/SCALING.md, the Kubernetes recipe)
# when docker can: `docker info` works, and the base image is here or a
# registry answers. Otherwise it says why and skips (exit 0): it never
# waits on a registry that cannot be reached. scripts/test.sh runs it.
set -uo pipefail
cd "$(dirname "$0")/.."
base=$(sed -n 's/^FROM[[:space:]]\+\([^[:space:]]\+\).*/\1/p' Dockerfile | head -1)
if ! command -v docker >/dev/null 2>&1; then
  echo "docker-image: skipped: docker is not installed"; exit 0
fi
if ! timeout 20 docker info >/dev/null 2>&1; then
  echo "docker-image: skipped: docker is installed but 'docker info' fails (no daemon, or no permission)"; exit 0
fi
pull=--pull=false
if ! docker image inspect "$base" >/dev/null 2>&1; then
  if ! timeout 30 docker manifest inspect "$base" >/dev/null 2>&1; then
    echo "docker-image: skipped: the base image $base is not here and no registry answers (offline?)"; exit 0
  fi
  pull=
fi
tag=shutterscope:ci-$$
if ! docker build $pull -t "$tag" .; then
  echo "docker-image: FAILED: docker build" >&2; exit 1
fi
docker run --rm "$tag" --version && docker run --rm "$tag" batch --help >/dev/null
rc=$?
docker image rm "$tag" >/dev/null 2>&1
[ $rc = 0 ] && echo "docker-image: built and ran $tag from $base" || echo "docker-image: FAILED: the image does not run" >&2
exit $rc
