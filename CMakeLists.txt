cmake_minimum_required(VERSION 3.18)
project(shutterscope VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

# -march=native tunes the whole build for this CPU; turn it off to build a
# binary for another machine of the same architecture.
option(SHUTTERSCOPE_NATIVE "Compile with -march=native" ON)
option(SHUTTERSCOPE_BUILD_TESTS "Build the GoogleTest suite" ON)
option(SHUTTERSCOPE_BUILD_BENCH "Build the Google Benchmark suites" ON)

set(CMAKE_CXX_FLAGS_RELEASE "-O3 -DNDEBUG")
add_compile_options(-Wall -Wextra -Wno-unused-parameter -fno-math-errno)
if(SHUTTERSCOPE_NATIVE)
  add_compile_options(-march=native)
endif()

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(OpenMP REQUIRED)
find_package(HDF5 REQUIRED COMPONENTS C)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs videoio)
find_package(nlohmann_json 3 REQUIRED)
find_package(CLI11 REQUIRED)

# Every layer is its own library so the dependency direction is enforced by
# the linker: kernels <- nn <- models <- estimator <- CLI.
file(GLOB SS_KERNELS_SRC CONFIGURE_DEPENDS kernels/*.cpp)
add_library(ss_kernels STATIC ${SS_KERNELS_SRC})
target_include_directories(ss_kernels PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(ss_kernels PUBLIC OpenMP::OpenMP_CXX Eigen3::Eigen)

file(GLOB SS_NN_SRC CONFIGURE_DEPENDS nn/*.cpp)
add_library(ss_nn STATIC ${SS_NN_SRC})
target_include_directories(ss_nn PUBLIC ${CMAKE_SOURCE_DIR} ${HDF5_INCLUDE_DIRS})
target_link_libraries(ss_nn PUBLIC ss_kernels ${HDF5_C_LIBRARIES})

file(GLOB SS_MODELS_SRC CONFIGURE_DEPENDS models/*.cpp)
if(SS_MODELS_SRC)
  add_library(ss_models STATIC ${SS_MODELS_SRC})
  target_link_libraries(ss_models PUBLIC ss_nn)
else()
  add_library(ss_models INTERFACE)
  target_link_libraries(ss_models INTERFACE ss_nn)
endif()

file(GLOB SS_EST_ALL CONFIGURE_DEPENDS estimator/*.cpp)
set(SS_EST_LIB_SRC ${SS_EST_ALL})
list(FILTER SS_EST_LIB_SRC EXCLUDE REGEX ".*/cli_[^/]*\\.cpp$")
set(SS_CLI_SRC ${SS_EST_ALL})
list(FILTER SS_CLI_SRC INCLUDE REGEX ".*/cli_[^/]*\\.cpp$")
add_library(ss_estimator STATIC ${SS_EST_LIB_SRC})
target_include_directories(ss_estimator PUBLIC ${OpenCV_INCLUDE_DIRS})
target_link_libraries(ss_estimator PUBLIC ss_models ${OpenCV_LIBS} nlohmann_json::nlohmann_json)
target_compile_definitions(ss_estimator PUBLIC SS_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
                                               SS_VERSION="${PROJECT_VERSION}")

add_executable(shutterscope ${SS_CLI_SRC})
target_link_libraries(shutterscope PRIVATE ss_estimator CLI11::CLI11)

if(SHUTTERSCOPE_BUILD_TESTS)
  find_package(GTest REQUIRED)
  enable_testing()
  include(GoogleTest)
  file(GLOB SS_TEST_SRC CONFIGURE_DEPENDS tests/*.cpp)
  add_executable(ss_tests ${SS_TEST_SRC})
  target_link_libraries(ss_tests PRIVATE ss_estimator GTest::gtest GTest::gtest_main)
  target_compile_definitions(ss_tests PRIVATE SS_BUILD_DIR="${CMAKE_BINARY_DIR}"
                                              SS_CLI_PATH="$<TARGET_FILE:shutterscope>")
  add_dependencies(ss_tests shutterscope)
  gtest_discover_tests(ss_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 900)
endif()

if(SHUTTERSCOPE_BUILD_BENCH)
  find_package(benchmark QUIET)
  if(benchmark_FOUND)
    file(GLOB SS_BENCH_SRC CONFIGURE_DEPENDS bench/*.cpp)
    if(SS_BENCH_SRC)
      add_executable(ss_bench ${SS_BENCH_SRC})
      # benchmark_main supplies main(), so no bench file has to own it.
      target_link_libraries(ss_bench PRIVATE ss_estimator benchmark::benchmark benchmark::benchmark_main)
    endif()
  endif()
endif()
