#!/usr/bin/env bash
# Peer benchmark: shutterscope's RAFT against PyTorch (as installed, and with
# OpenBLAS) and ONNX Runtime, on the same inputs, in one invocation. Prints a
# table of median time, peak RSS (os.wait4 of each child process) and the
# ratios to shutterscope for RAFT-small and RAFT-large.
#
# Benchmark tooling only: nothing in shutterscope links any peer, and this is
# not part of the test suite.
#
# Setup (once):
#   cmake -S . -B build-peer -DCMAKE_BUILD_TYPE=Release && cmake --build build-peer -j2
#   apt-get install libopenblas0-pthread      # then restore the reference BLAS as the
#       # system default, since this package's postinst makes itself the alternative:
#       # update-alternatives --set libblas.so.3-x86_64-linux-gnu /usr/lib/x86_64-linux-gnu/blas/libblas.so.3
#       # update-alternatives --set liblapack.so.3-x86_64-linux-gnu /usr/lib/x86_64-linux-gnu/lapack/liblapack.so.3
#       # (the OpenBLAS peer selects it per process with LD_LIBRARY_PATH)
#   (cd bench/peers && ONNXRUNTIME_NODE_INSTALL=skip npm install --no-save --no-package-lock onnxruntime-node)
#
# Run (full protocol: 440x1024, 12 iterations, 2 threads, median of 3 after a warm-up):
#   bench/peers/run_peers.sh
# Smoke test:
#   bench/peers/run_peers.sh --height 128 --width 256 --reps 1 --models small
# Other options: --engines shutterscope,pytorch,pytorch+openblas,onnxruntime
#   --threads N --iters N --json-out FILE --timeout S. Environment: SS_BUILD (build dir with the
#   static libraries, default build-peer), PEERS_CACHE (where the driver and the exported .onnx
#   files go, default $SS_BUILD/cache/peers; never committed).
#
# Inputs: one frame pair (a smooth texture and the same texture shifted by
# (3, 2) px), written once as raw uint8 into the cache and read by every
# engine, each normalising it as RAFT does. Weights: shutterscope runs the
# committed random fixtures (tests/data/raft_*_random_weights.h5, real
# architecture); PyTorch and the ONNX export use torchvision's default init at
# seed 0, so ONNX Runtime's flow must match PyTorch's (the table prints both
# mean |flow|). Speed does not depend on the weight values. The ONNX export
# (slow under netlib BLAS: 5 and 13 minutes on the loaded machine) is done
# once per size and cached; it is not timed. OMP_WAIT_POLICY defaults to
# passive for every engine (set it to override).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
build="${SS_BUILD:-$root/build-peer}"
cache="${PEERS_CACHE:-$build/cache/peers}"
mkdir -p "$cache"

driver="$("$here/build_driver.sh" "$build" "$cache")"

exec /usr/bin/python3 "$here/run_peers.py" --ss-bin "$driver" --cache "$cache" "$@"
