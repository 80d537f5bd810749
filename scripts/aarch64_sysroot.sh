#!/usr/bin/env bash
# The arm64 libraries the emulated suite links (scripts/test_aarch64_qemu.sh):
# Debian's own arm64 HDF5, libaec/szip and zlib packages, downloaded with
# apt-get and unpacked into a private folder, not installed. libhdf5-dev is
# not Multi-Arch: same, so libhdf5-dev:arm64 cannot be installed beside the
# amd64 one; unpacked, both coexist. Only static archives and headers are
# used: the test executable is linked statically and needs no arm64 libc at
# run time. About 3.6 MB of .deb files.
#   usage: scripts/aarch64_sysroot.sh SYSROOT_DIR   (idempotent; root for apt-get update)
#   exits 77 when the arm64 package lists cannot be had (not root, offline).
set -euo pipefail
root_dir="$1"
debs=(libhdf5-dev libaec-dev zlib1g-dev)
stamp="$root_dir/.complete"
[[ -f "$stamp" ]] && exit 0
if ! dpkg --print-foreign-architectures | grep -qx arm64; then
  if [[ "$(id -u)" != 0 ]]; then
    echo "aarch64_sysroot: arm64 is not a dpkg architecture here (as root: dpkg --add-architecture arm64 && apt-get update)" >&2
    exit 77
  fi
  dpkg --add-architecture arm64
  apt-get update -qq || { echo "aarch64_sysroot: apt-get update failed" >&2; exit 77; }
fi
mkdir -p "$root_dir/debs"
(cd "$root_dir/debs" && apt-get download -qq "${debs[@]/%/:arm64}" 2>/dev/null) || {
  # the lists may predate the architecture: refresh once
  [[ "$(id -u)" == 0 ]] && apt-get update -qq && (cd "$root_dir/debs" && apt-get download -qq "${debs[@]/%/:arm64}")
} || { echo "aarch64_sysroot: cannot download ${debs[*]} for arm64" >&2; exit 77; }
for d in "$root_dir"/debs/*.deb; do dpkg-deb -x "$d" "$root_dir"; done
touch "$stamp"
echo "aarch64_sysroot: unpacked ${debs[*]} (arm64) into $root_dir"
