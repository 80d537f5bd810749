#!/usr/bin/env bash
# Compiles bench/peers/ss_raft_time.cpp against a build dir's static libraries
# (the Release build's flags; no -march, like the portable product build, so
# no inline function of the driver can carry AVX-512 into shared code) when it is missing or older than its
# inputs, and prints its path. Used by run_peers.sh and memory.sh.
#   bench/peers/build_driver.sh BUILD_DIR OUT_DIR
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
build="$1"
out="$2"
mkdir -p "$out"
for lib in libss_models.a libss_nn.a libss_kernels.a; do
  [[ -f "$build/$lib" ]] || { echo "build_driver: $build/$lib missing; build first (see the top of run_peers.sh)" >&2; exit 1; }
done
driver="$out/ss_raft_time"
if [[ ! -x "$driver" || "$here/ss_raft_time.cpp" -nt "$driver" || "$root/bench/textured_frame.h" -nt "$driver" || "$build/libss_models.a" -nt "$driver" ||
      "$build/libss_kernels.a" -nt "$driver" || "$build/libss_nn.a" -nt "$driver" ]]; then
  echo "# compiling $driver" >&2
  c++ -std=gnu++17 -O3 -DNDEBUG -fopenmp -fno-math-errno \
    -I"$root" -I/usr/include/hdf5/serial \
    "$here/ss_raft_time.cpp" -o "$driver.tmp" \
    "$build/libss_models.a" "$build/libss_nn.a" "$build/libss_kernels.a" \
    -L/usr/lib/x86_64-linux-gnu/hdf5/serial -lhdf5
  mv "$driver.tmp" "$driver"
fi
echo "$driver"
