cmake_minimum_required(VERSION 3.18)
project(shutterscope VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

# The optimized kernels are compiled once per ISA and picked at run time
# (kernels/isa.h), so the default build is one portable binary that uses
# AVX-512 or AVX2+FMA where the CPU has them. SHUTTERSCOPE_NATIVE adds
# -march=native to everything else (layers, models, estimator, references):
# a binary for this CPU only.
option(SHUTTERSCOPE_NATIVE "Compile the non-kernel code with -march=native (binary for this CPU only)" OFF)
option(SHUTTERSCOPE_BUILD_TESTS "Build the GoogleTest suite" ON)
option(SHUTTERSCOPE_BUILD_BENCH "Build the Google Benchmark suites" ON)
# Video files go through OpenCV's videoio in a module the executable loads the
# first time a video is opened (estimator/input/media.h). OFF: no module and
# no videoio at all; a video input is "built without video support" (exit
# 10), folders of PNG/PPM frames work as before.
option(SHUTTERSCOPE_VIDEO "Read and write video files (OpenCV videoio, loaded on first use)" ON)
# Static linking as far as Debian's archives go (README, "Build options"):
# libstdc++, libgcc, libgomp, OpenCV core/imgproc, HDF5 (with szip, libaec,
# zlib) and libpng from their .a files. The OpenCV modules cannot be
# dlopen()ed beside a static OpenCV core, so this implies no video and no
# imgcodecs: PNG and binary PPM/PGM only.
option(SHUTTERSCOPE_STATIC "Link statically where Debian ships archives (implies SHUTTERSCOPE_VIDEO=OFF, PNG/PPM only)" OFF)
set(SS_VIDEO ${SHUTTERSCOPE_VIDEO})
set(SS_IMGCODECS ON)
if(SHUTTERSCOPE_STATIC)
  set(SS_VIDEO OFF)
  set(SS_IMGCODECS OFF)
endif()

set(CMAKE_CXX_FLAGS_RELEASE "-O3 -DNDEBUG")
add_compile_options(-Wall -Wextra -Wno-unused-parameter -fno-math-errno)

# Sanitizers for every target (scripts/test_sanitizers.sh builds such a tree
# in build-asan and runs part of the suite in it). ON means address,undefined;
# any other value is passed to -fsanitize= as is. Undefined behaviour aborts
# (-fno-sanitize-recover) so that ctest sees it as a failure, not a log line.
set(SHUTTERSCOPE_SANITIZE "" CACHE STRING "Build with -fsanitize=VALUE (ON: address,undefined; empty: no sanitizer)")
# libFuzzer targets (tests/fuzz, clang only); they need a sanitizer to be
# worth running, so a fuzz build without SHUTTERSCOPE_SANITIZE gets ON.
option(SHUTTERSCOPE_FUZZ "Build the libFuzzer targets in tests/fuzz (clang only)" OFF)
if(SHUTTERSCOPE_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "SHUTTERSCOPE_FUZZ needs clang (libFuzzer): configure with -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_C_COMPILER=clang")
  endif()
  if(NOT SHUTTERSCOPE_SANITIZE)
    set(SHUTTERSCOPE_SANITIZE ON)
  endif()
  # Coverage feedback for libFuzzer in every library; the fuzz executables
  # link the fuzzer itself (tests/fuzz/CMakeLists.txt).
  add_compile_options(-fsanitize=fuzzer-no-link)
endif()
if(SHUTTERSCOPE_SANITIZE)
  if(SHUTTERSCOPE_SANITIZE STREQUAL "ON")
    set(SS_SANITIZERS address,undefined)
  else()
    set(SS_SANITIZERS ${SHUTTERSCOPE_SANITIZE})
  endif()
  add_compile_options(-fsanitize=${SS_SANITIZERS} -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=${SS_SANITIZERS})
  message(STATUS "shutterscope sanitizers: ${SS_SANITIZERS}")
endif()

find_package(OpenMP REQUIRED)
if(SHUTTERSCOPE_STATIC)
  # FindOpenMP names libgomp.so by its path; the archive instead.
  find_library(SS_GOMP_A libgomp.a HINTS ${CMAKE_CXX_IMPLICIT_LINK_DIRECTORIES} REQUIRED)
  set_property(TARGET OpenMP::OpenMP_CXX PROPERTY INTERFACE_LINK_LIBRARIES ${SS_GOMP_A} pthread ${CMAKE_DL_LIBS})
endif()

# Kernel ISA copies: every kernels/*_isa.cpp is compiled once per ISA into an
# object library with that ISA's flags and -DSS_KERNEL_ISA_<ISA>
# (kernels/isa_config.h puts the code in namespace ss::kernels::isa_<isa>).
# The flags are whole feature levels, and isa.cpp tests the same levels at
# run time. These targets are created before -march=native is added below,
# so each copy keeps exactly its own ISA even in a native build.
# The layers, bottom up: core <- kernels <- nn <- models <- estimator (the
# CLI is estimator/cli_*.cpp). Each layer's sources compile against an
# include root of their own that holds only that layer and the ones below it
# (symbolic links in the build tree), so `#include "nn/..."` in kernels/ or
# `#include "estimator/..."` in models/ does not compile: header-only
# dependencies are enforced too, not just the link order.
# tests/check_layers.sh states the same rule for CI and names the offender.
set(SS_LAYERS core kernels nn models estimator)
set(SS_LAYER_BELOW)
foreach(layer IN LISTS SS_LAYERS)
  list(APPEND SS_LAYER_BELOW ${layer})
  set(SS_ROOT_${layer} ${CMAKE_BINARY_DIR}/layer_roots/${layer})
  file(MAKE_DIRECTORY ${SS_ROOT_${layer}})
  foreach(visible IN LISTS SS_LAYER_BELOW)
    if(NOT EXISTS ${SS_ROOT_${layer}}/${visible})
      file(CREATE_LINK ${CMAKE_SOURCE_DIR}/${visible} ${SS_ROOT_${layer}}/${visible} SYMBOLIC)
    endif()
  endforeach()
endforeach()

file(GLOB SS_KERNELS_ISA_SRC CONFIGURE_DEPENDS kernels/*_isa.cpp)
if(CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64|amd64)$")
  set(SS_KERNEL_ISAS avx512 avx2 scalar)
  set(SS_ISA_FLAGS_avx512 -march=x86-64-v4 -mtune=generic)
  set(SS_ISA_FLAGS_avx2 -march=x86-64-v3 -mtune=generic)
  set(SS_ISA_FLAGS_scalar -march=x86-64 -mtune=generic)
elseif(CMAKE_SYSTEM_PROCESSOR MATCHES "^(aarch64|arm64|ARM64)$")
  set(SS_KERNEL_ISAS neon scalar)  # Advanced SIMD is the AArch64 baseline: no flags
else()
  set(SS_KERNEL_ISAS scalar)
endif()
set(SS_KERNEL_ISA_OBJECTS)
set(SS_KERNEL_ISA_DEFS)
foreach(isa IN LISTS SS_KERNEL_ISAS)
  string(TOUPPER ${isa} ISA)
  add_library(ss_kernels_${isa} OBJECT ${SS_KERNELS_ISA_SRC})
  target_include_directories(ss_kernels_${isa} PRIVATE ${SS_ROOT_kernels})
  target_compile_definitions(ss_kernels_${isa} PRIVATE SS_KERNEL_ISA_${ISA})
  target_compile_options(ss_kernels_${isa} PRIVATE ${SS_ISA_FLAGS_${isa}})
  target_link_libraries(ss_kernels_${isa} PRIVATE OpenMP::OpenMP_CXX)
  list(APPEND SS_KERNEL_ISA_OBJECTS $<TARGET_OBJECTS:ss_kernels_${isa}>)
  list(APPEND SS_KERNEL_ISA_DEFS SS_BUILT_ISA_${ISA}=1)
endforeach()
message(STATUS "shutterscope kernel ISA copies: ${SS_KERNEL_ISAS}")

if(SHUTTERSCOPE_NATIVE)
  add_compile_options(-march=native)
endif()
find_package(HDF5 REQUIRED COMPONENTS C)
# The executable links only core and imgproc; imgcodecs and videoio are in
# the lazily loaded modules (and the tests, which write videos themselves).
set(SS_OPENCV_COMPONENTS core imgproc)
if(SS_IMGCODECS OR SHUTTERSCOPE_BUILD_TESTS)
  list(APPEND SS_OPENCV_COMPONENTS imgcodecs)
endif()
if(SS_VIDEO)
  list(APPEND SS_OPENCV_COMPONENTS videoio)
endif()
find_package(OpenCV REQUIRED COMPONENTS ${SS_OPENCV_COMPONENTS})
find_package(PNG REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(CLI11 REQUIRED)
# Eigen (header-only): the estimator's 2-vector maths and the tests'
# independent GEMM/convolution references (tests/eigen_reference.h). Never in
# the kernels: it fixes its SIMD at compile time (README, "Set up").
find_package(Eigen3 3.3 REQUIRED NO_MODULE)

# Every layer is its own library (core is headers only) so the dependency
# direction is enforced by the linker as well: kernels <- nn <- models <-
# estimator <- CLI.
file(GLOB SS_KERNELS_SRC CONFIGURE_DEPENDS kernels/*.cpp)
list(REMOVE_ITEM SS_KERNELS_SRC ${SS_KERNELS_ISA_SRC})
add_library(ss_kernels STATIC ${SS_KERNELS_SRC} ${SS_KERNEL_ISA_OBJECTS})
target_include_directories(ss_kernels PUBLIC ${SS_ROOT_kernels})
target_compile_definitions(ss_kernels PRIVATE ${SS_KERNEL_ISA_DEFS})
target_link_libraries(ss_kernels PUBLIC OpenMP::OpenMP_CXX)

file(GLOB SS_NN_SRC CONFIGURE_DEPENDS nn/*.cpp)
add_library(ss_nn STATIC ${SS_NN_SRC})
target_include_directories(ss_nn PUBLIC ${SS_ROOT_nn} ${HDF5_INCLUDE_DIRS})
# HDF5 from its archive by default: Debian's libhdf5_serial.so needs libcurl,
# libcrypto, GnuTLS, Kerberos, LDAP, ... (its S3 driver; 33 libraries) and
# that dynamic linking was 20 of the 46 ms CPU of `--version`
# (BENCHMARKS.md, "Start-up"); the archive (in libhdf5-dev) is built without
# that driver and needs only szip/libaec and zlib.
option(SHUTTERSCOPE_STATIC_HDF5 "Link HDF5 from its static archive (Debian's libhdf5-dev ships it)" ON)
if(SHUTTERSCOPE_STATIC OR SHUTTERSCOPE_STATIC_HDF5)
  find_library(SS_HDF5_A NAMES libhdf5_serial.a libhdf5.a PATH_SUFFIXES hdf5/serial)
  find_library(SS_SZ_A libsz.a)
  find_library(SS_AEC_A libaec.a)
endif()
if(SHUTTERSCOPE_STATIC)
  find_library(SS_Z_A libz.a)
endif()
if((SHUTTERSCOPE_STATIC OR SHUTTERSCOPE_STATIC_HDF5) AND SS_HDF5_A AND SS_SZ_A AND SS_AEC_A AND (SS_Z_A OR NOT SHUTTERSCOPE_STATIC))
  if(SHUTTERSCOPE_STATIC)
    set(SS_HDF5_LINK ${SS_HDF5_A} ${SS_SZ_A} ${SS_AEC_A} ${SS_Z_A} ${CMAKE_DL_LIBS} m)
  else()
    find_package(ZLIB REQUIRED)  # shared: libpng and OpenCV load it anyway
    set(SS_HDF5_LINK ${SS_HDF5_A} ${SS_SZ_A} ${SS_AEC_A} ZLIB::ZLIB ${CMAKE_DL_LIBS} m)
  endif()
  message(STATUS "shutterscope: HDF5 linked from ${SS_HDF5_A}")
elseif(SHUTTERSCOPE_STATIC)
  message(FATAL_ERROR "SHUTTERSCOPE_STATIC needs libhdf5_serial.a, libsz.a, libaec.a and libz.a (libhdf5-dev, libaec-dev, zlib1g-dev)")
else()
  set(SS_HDF5_LINK ${HDF5_C_LIBRARIES})
endif()
target_link_libraries(ss_nn PUBLIC ss_kernels ${SS_HDF5_LINK})

file(GLOB SS_MODELS_SRC CONFIGURE_DEPENDS models/*.cpp)
if(SS_MODELS_SRC)
  add_library(ss_models STATIC ${SS_MODELS_SRC})
  target_include_directories(ss_models PUBLIC ${SS_ROOT_models})
  target_link_libraries(ss_models PUBLIC ss_nn)
else()
  add_library(ss_models INTERFACE)
  target_link_libraries(ss_models INTERFACE ss_nn)
endif()

# estimator/ by purpose (method, input, synth, eval, viz, report); its cli/
# folder is the executable.
file(GLOB SS_EST_LIB_SRC CONFIGURE_DEPENDS estimator/method/*.cpp estimator/input/*.cpp estimator/synth/*.cpp
     estimator/eval/*.cpp estimator/viz/*.cpp estimator/report/*.cpp)
file(GLOB SS_CLI_SRC CONFIGURE_DEPENDS estimator/cli/*.cpp)
list(REMOVE_ITEM SS_CLI_SRC ${CMAKE_SOURCE_DIR}/estimator/cli/main.cpp)
# media.cpp (the module loader) is compiled per variant below.
list(REMOVE_ITEM SS_EST_LIB_SRC ${CMAKE_SOURCE_DIR}/estimator/input/media.cpp)
# The estimator links no OpenCV: the pictures draw through
# libshutterscope_draw.so (estimator/input/media.h), loaded on first use. The
# static build cannot dlopen() a module beside a static OpenCV, so there the
# draw module's code is linked into the executable (ss_media, below) with
# OpenCV core and imgproc from their archives.
if(SHUTTERSCOPE_STATIC)
  foreach(m core imgproc)
    find_library(SS_OPENCV_${m}_A libopencv_${m}.a REQUIRED)
  endforeach()
  find_library(SS_PNG_A libpng16.a REQUIRED)
  # Debian's opencv_core.a was built with TBB and OpenGL interop; those two
  # have no archive and stay shared.
  set(SS_DRAW_LINK ${SS_OPENCV_imgproc_A} ${SS_OPENCV_core_A} tbb GLX)
  set(SS_PNG_LINK ${SS_PNG_A} ${SS_Z_A})
else()
  set(SS_PNG_LINK PNG::PNG)
endif()
add_library(ss_estimator STATIC ${SS_EST_LIB_SRC})
target_include_directories(ss_estimator PUBLIC ${SS_ROOT_estimator})
target_link_libraries(ss_estimator PUBLIC ss_models ${SS_PNG_LINK} nlohmann_json::nlohmann_json)
target_link_libraries(ss_estimator PRIVATE Eigen3::Eigen)
target_compile_definitions(ss_estimator PUBLIC SS_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
                                               SS_VERSION="${PROJECT_VERSION}")

# The module loader, once per variant: ss_media is this build's, and
# ss_media_novideo the SHUTTERSCOPE_VIDEO=OFF one, for the
# shutterscope-novideo executable the tests run (the same objects otherwise,
# so the variant costs one small compile and one link). Every executable
# links ss_estimator and then exactly one of them.
function(ss_add_media name video imgcodecs)
  if(SHUTTERSCOPE_STATIC)
    add_library(${name} STATIC estimator/input/media.cpp estimator/input/modules/draw_module.cpp)
    target_include_directories(${name} PRIVATE ${OpenCV_INCLUDE_DIRS})
    target_compile_definitions(${name} PRIVATE SS_DRAW_LINKED=1)
    target_link_libraries(${name} PUBLIC ${SS_DRAW_LINK})
  else()
    add_library(${name} STATIC estimator/input/media.cpp)
  endif()
  target_include_directories(${name} PUBLIC ${SS_ROOT_estimator})
  target_compile_definitions(${name} PRIVATE SS_WITH_VIDEO_MODULE=${video} SS_WITH_IMGCODECS_MODULE=${imgcodecs})
  target_link_libraries(${name} PUBLIC ${CMAKE_DL_LIBS})
endfunction()
if(SS_VIDEO)
  set(SS_VIDEO_01 1)
else()
  set(SS_VIDEO_01 0)
endif()
if(SS_IMGCODECS)
  set(SS_IMGCODECS_01 1)
else()
  set(SS_IMGCODECS_01 0)
endif()
ss_add_media(ss_media ${SS_VIDEO_01} ${SS_IMGCODECS_01})

# The shared modules, written beside the executables (where media.cpp looks
# first) and installed into lib/shutterscope. They link OpenCV only: the
# estimator's code stays in the executable.
function(ss_add_module name src)
  add_library(${name} MODULE ${src})
  target_include_directories(${name} PRIVATE ${SS_ROOT_estimator} ${OpenCV_INCLUDE_DIRS})
  target_link_libraries(${name} PRIVATE ${ARGN})
  set_target_properties(${name} PROPERTIES CXX_VISIBILITY_PRESET hidden LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
  # Every symbol resolved at link time, except in a clang sanitizer or fuzz
  # tree: clang links the sanitizer runtimes and libFuzzer's coverage hooks
  # into the executable only, so a module's references to them stay open
  # until it is loaded (scripts/fuzz.sh's build failed on exactly that).
  if(NOT (SHUTTERSCOPE_SANITIZE AND CMAKE_CXX_COMPILER_ID MATCHES "Clang"))
    target_link_options(${name} PRIVATE -Wl,--no-undefined)
  endif()
  install(TARGETS ${name} LIBRARY DESTINATION lib/shutterscope)
endfunction()
if(NOT SHUTTERSCOPE_STATIC)
  ss_add_module(shutterscope_draw estimator/input/modules/draw_module.cpp opencv_core opencv_imgproc)
endif()
if(SS_IMGCODECS)
  ss_add_module(shutterscope_imgcodecs estimator/input/modules/imgcodecs_module.cpp opencv_core opencv_imgcodecs)
endif()
if(SS_VIDEO)
  ss_add_module(shutterscope_video estimator/input/modules/video_module.cpp opencv_core opencv_imgproc opencv_videoio)
endif()

# The command line without main() (the CLI fuzzer links it too), once for
# shutterscope and the test variant. An object library, not a static one:
# each command registers itself from a static object nothing refers to,
# which a static library's link would drop.
add_library(ss_cli OBJECT ${SS_CLI_SRC})
target_link_libraries(ss_cli PUBLIC ss_estimator CLI11::CLI11)
add_executable(shutterscope estimator/cli/main.cpp $<TARGET_OBJECTS:ss_cli>)
target_link_libraries(shutterscope PRIVATE ss_estimator ss_media CLI11::CLI11)
if(SHUTTERSCOPE_STATIC)
  # glibc stays shared (dlopen, NSS, and Debian has no static libtbb/libGLX).
  target_link_options(shutterscope PRIVATE -static-libstdc++ -static-libgcc)
  target_link_options(shutterscope PRIVATE -Wl,--as-needed)
endif()
install(TARGETS shutterscope RUNTIME DESTINATION bin)
if(SS_VIDEO AND SHUTTERSCOPE_BUILD_TESTS)
  ss_add_media(ss_media_novideo 0 ${SS_IMGCODECS_01})
  add_executable(shutterscope-novideo estimator/cli/main.cpp $<TARGET_OBJECTS:ss_cli>)
  target_link_libraries(shutterscope-novideo PRIVATE ss_estimator ss_media_novideo CLI11::CLI11)
endif()

if(SHUTTERSCOPE_BUILD_TESTS)
  find_package(GTest REQUIRED)
  enable_testing()
  include(GoogleTest)
  file(GLOB SS_TEST_SRC CONFIGURE_DEPENDS tests/*.cpp)
  # A part of the suite, for the sanitizer run that CI can afford
  # (scripts/test_sanitizers.sh, SS_SANITIZER_SET=ci): the test files named here, by base
  # name, plus the helpers every test file may use. Empty: every file.
  set(SHUTTERSCOPE_TEST_FILES "" CACHE STRING "Build ss_tests from these tests/*.cpp only (base names, ;-separated)")
  if(SHUTTERSCOPE_TEST_FILES)
    set(SS_TEST_SRC tests/test_env.cpp tests/golden.cpp)
    foreach(t ${SHUTTERSCOPE_TEST_FILES})
      if(NOT EXISTS ${CMAKE_SOURCE_DIR}/tests/${t}.cpp)
        message(FATAL_ERROR "SHUTTERSCOPE_TEST_FILES: tests/${t}.cpp does not exist")
      endif()
      list(APPEND SS_TEST_SRC tests/${t}.cpp)
    endforeach()
  endif()
  add_executable(ss_tests ${SS_TEST_SRC})
  # tests/test_option_rules.cpp feeds the executable's own parser (build_app)
  # without running it, as the CLI fuzzer does.
  target_sources(ss_tests PRIVATE $<TARGET_OBJECTS:ss_cli>)
  target_link_libraries(ss_tests PRIVATE CLI11::CLI11)
  target_include_directories(ss_tests PRIVATE ${CMAKE_SOURCE_DIR} ${OpenCV_INCLUDE_DIRS})  # tests/ and bench/ see every layer
  # The tests make their own test videos and images with OpenCV (an
  # independent writer), so they link imgcodecs (and videoio) directly.
  set(SS_TEST_OPENCV opencv_core opencv_imgproc opencv_imgcodecs)
  if(SS_VIDEO)
    list(APPEND SS_TEST_OPENCV opencv_videoio)
  endif()
  target_link_libraries(ss_tests PRIVATE ss_estimator ss_media ${SS_TEST_OPENCV} Eigen3::Eigen GTest::gtest GTest::gtest_main)
  target_compile_definitions(ss_tests PRIVATE SS_BUILD_DIR="${CMAKE_BINARY_DIR}"
                                              SS_CLI_PATH="$<TARGET_FILE:shutterscope>")
  add_dependencies(ss_tests shutterscope)
  # A disk that fills at the N-th write, preloaded into the executable by the
  # output fault tests (tests/fault/fault_shim.c).
  add_library(ss_fault_shim SHARED tests/fault/fault_shim.c)
  target_link_libraries(ss_fault_shim PRIVATE ${CMAKE_DL_LIBS})
  add_dependencies(ss_tests ss_fault_shim)
  set_property(SOURCE tests/test_output_faults.cpp APPEND PROPERTY COMPILE_DEFINITIONS
               SS_FAULT_SHIM_PATH="$<TARGET_FILE:ss_fault_shim>")
  # tests/video_support.h: the files that read or write videos (only they
  # see the flag, so switching it recompiles only them).
  set_source_files_properties(tests/test_video.cpp tests/test_cli_estimate.cpp tests/test_cli_estimate_eval.cpp
                              tests/test_real_footage.cpp tests/test_media.cpp tests/test_gpmf.cpp
                              PROPERTIES COMPILE_DEFINITIONS SS_TESTS_HAVE_VIDEO=${SS_VIDEO_01})
  if(SS_VIDEO)
    add_dependencies(ss_tests shutterscope_video shutterscope-novideo)
    set_property(SOURCE tests/test_media.cpp APPEND PROPERTY COMPILE_DEFINITIONS
                 SS_CLI_NOVIDEO_PATH="$<TARGET_FILE:shutterscope-novideo>")
  endif()
  if(SS_IMGCODECS)
    add_dependencies(ss_tests shutterscope_imgcodecs)
  endif()
  if(NOT SHUTTERSCOPE_STATIC)
    add_dependencies(ss_tests shutterscope_draw)
  endif()
  # What "a blur of L px" means, for the training renderer and the clip
  # renderer, against an interpolation-free box (issue: flow-guided length).
  add_test(NAME BlurLengthConvention
           COMMAND /usr/bin/python3 ${CMAKE_SOURCE_DIR}/weights-tools/blurlength/check_convention.py
                   $<TARGET_FILE:shutterscope>)
  set_tests_properties(BlurLengthConvention PROPERTIES ENVIRONMENT "SHUTTERSCOPE_SHARED=${CMAKE_SOURCE_DIR}/../shared"
                       SKIP_RETURN_CODE 77)
  gtest_discover_tests(ss_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 900)
  # No layer includes a header of a layer above it (the include roots above
  # make the build fail; this names the file and the rule).
  add_test(NAME LayerIncludes COMMAND bash ${CMAKE_SOURCE_DIR}/tests/check_layers.sh ${CMAKE_SOURCE_DIR})
  # ...and the check itself fails on a planted violation of each rule.
  add_test(NAME LayerIncludesCatchPlantedViolations
           COMMAND bash ${CMAKE_SOURCE_DIR}/tests/check_layers_selftest.sh ${CMAKE_SOURCE_DIR})
  # Only the ISA copies may contain AVX/AVX-512/BMI instructions: a portable
  # binary whose baseline code picked up one (an inline function merged from
  # an ISA copy) would die with SIGILL on an older CPU. Meaningless in a
  # native build, where all code is compiled for this CPU.
  if(NOT SHUTTERSCOPE_NATIVE AND CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64|amd64)$")
    add_test(NAME KernelIsaIsolation
             COMMAND bash ${CMAKE_SOURCE_DIR}/tests/check_isa_isolation.sh $<TARGET_FILE:shutterscope>
                     $<TARGET_FILE:ss_tests>)
    # The NEON copy cannot run here, but it must keep compiling (issue #5).
    # Always registered: where clang++ is missing the script exits 77 (ctest:
    # skipped, with the reason), so the check never vanishes silently.
    find_program(SS_CLANGXX clang++)
    if(NOT SS_CLANGXX)
      set(SS_CLANGXX clang++)  # looked up again when the test runs
    endif()
    add_test(NAME KernelsCompileForAarch64 COMMAND bash ${CMAKE_SOURCE_DIR}/scripts/check_aarch64_kernels.sh ${SS_CLANGXX})
    set_tests_properties(KernelsCompileForAarch64 PROPERTIES SKIP_RETURN_CODE 77)
    # ...and pass the unit and golden tests of kernels/, nn/ and models/:
    # cross-compiled and run under qemu-aarch64 (skipped, exit 77, where the
    # cross compiler or qemu-user is missing).
    add_test(NAME TestsOnAarch64Emulated
             COMMAND bash ${CMAKE_SOURCE_DIR}/scripts/test_aarch64_qemu.sh ${CMAKE_BINARY_DIR}/aarch64-tests)
    # The script's default set, "ci": every case but the long repeats it
    # lists (SS_AARCH64_SUITE=full runs those too, by hand), linked against
    # the arm64 HDF5 that setup.sh unpacks.
    set_tests_properties(TestsOnAarch64Emulated PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 1800
                         ENVIRONMENT "SS_AARCH64_SYSROOT=${CMAKE_BINARY_DIR}/aarch64-sysroot")
  endif()
endif()

# The fuzz targets: libFuzzer executables in a fuzz build, and in every test
# build a replay of their committed corpus as ctest cases (FuzzCorpus.*).
if(SHUTTERSCOPE_FUZZ OR SHUTTERSCOPE_BUILD_TESTS)
  add_subdirectory(tests/fuzz)
endif()

if(SHUTTERSCOPE_BUILD_BENCH)
  find_package(benchmark QUIET)
  if(benchmark_FOUND)
    file(GLOB SS_BENCH_SRC CONFIGURE_DEPENDS bench/*.cpp)
    if(SS_BENCH_SRC)
      add_executable(ss_bench ${SS_BENCH_SRC})
      # benchmark_main supplies main(), so no bench file has to own it.
      target_include_directories(ss_bench PRIVATE ${CMAKE_SOURCE_DIR})
      target_link_libraries(ss_bench PRIVATE ss_estimator ss_media benchmark::benchmark benchmark::benchmark_main)
    endif()
  endif()
endif()
