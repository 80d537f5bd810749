#!/usr/bin/env bash
# Installs what is missing (Debian, as root, non-interactive, idempotent) and
# builds shutterscope into ./build. Safe to run again: it only installs absent
# packages and rebuilds what changed.
set -euo pipefail
cd "$(dirname "$0")/.."

# Build: compiler, CMake, the C++ libraries. Reference/golden data: Debian's
# torch + torchvision (PyTorch reference), numpy + h5py (converters, fixtures);
# python3-opencv renders the blur net's synthetic training and evaluation data
# (weights-tools/blurnet/synth.py, offline tooling, not the product).
PKGS=(build-essential cmake pkg-config libopencv-dev libpng-dev libhdf5-dev nlohmann-json3-dev libcli11-dev libeigen3-dev
      libgtest-dev libbenchmark-dev libomp-dev
      python3 python3-numpy python3-h5py python3-torch python3-torchvision python3-protobuf python3-skimage python3-opencv
      opencv-doc ffmpeg
      g++-aarch64-linux-gnu qemu-user googletest  # the aarch64 suite, run under emulation (README)
      clang llvm)  # KernelsCompileForAarch64 (the NEON copy compiled by clang++, disassembled by llvm-objdump); libFuzzer for tests/fuzz (scripts/fuzz.sh)
missing=()
for p in "${PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" != 0 ]; then
    echo "setup: missing Debian packages: ${missing[*]} (run this script as root to install them)" >&2
    exit 1
  fi
  echo "setup: installing ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

BUILD_DIR=${SHUTTERSCOPE_BUILD_DIR:-build}
# Debian's arm64 HDF5/libaec/zlib packages, unpacked (not installed) for the
# emulated aarch64 suite (scripts/aarch64_sysroot.sh; adds the arm64 dpkg
# architecture once). Where that cannot be done the suite runs the kernel
# tests only and says so.
bash scripts/aarch64_sysroot.sh "$BUILD_DIR/aarch64-sysroot" || echo "setup: no arm64 sysroot (the emulated suite will run the kernel tests only)" >&2
cmake -S . -B "$BUILD_DIR" -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "$BUILD_DIR" -j"$(nproc)"
