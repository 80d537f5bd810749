# Cross-compiling for AArch64 Linux with Debian's g++-aarch64-linux-gnu:
#   cmake -S . -B build-aarch64 -DCMAKE_TOOLCHAIN_FILE=cmake/aarch64-linux-gnu.cmake \
#         -DSS_AARCH64_SYSROOT=/path/to/arm64/root ...
# The libraries are looked up only in the arm64 sysroot (the multiarch
# /usr/lib/aarch64-linux-gnu of this machine when SS_AARCH64_SYSROOT is not
# given, or the folder scripts/aarch64_sysroot.sh extracts Debian's arm64
# packages into); programs (python, bash) on the host. The executables run
# under qemu-aarch64 (CMAKE_CROSSCOMPILING_EMULATOR, so ctest and
# gtest_discover_tests can run them here). scripts/test_aarch64_qemu.sh is
# what CI runs.
set(CMAKE_SYSTEM_NAME Linux)
set(CMAKE_SYSTEM_PROCESSOR aarch64)
set(CMAKE_C_COMPILER aarch64-linux-gnu-gcc)
set(CMAKE_CXX_COMPILER aarch64-linux-gnu-g++)
set(SS_AARCH64_SYSROOT "" CACHE PATH "Root holding the arm64 libraries and headers (usr/lib/aarch64-linux-gnu, usr/include)")
if(SS_AARCH64_SYSROOT)
  set(CMAKE_FIND_ROOT_PATH ${SS_AARCH64_SYSROOT})
  set(CMAKE_CROSSCOMPILING_EMULATOR qemu-aarch64 -L ${SS_AARCH64_SYSROOT})
else()
  set(CMAKE_FIND_ROOT_PATH /usr/aarch64-linux-gnu)
  set(CMAKE_CROSSCOMPILING_EMULATOR qemu-aarch64 -L /usr/aarch64-linux-gnu)
endif()
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_PACKAGE ONLY)
