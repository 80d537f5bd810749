# Fuzz targets (docs/ROBUSTNESS.md). Each fuzz_<name>.cpp defines
# LLVMFuzzerTestOneInput and is built two ways:
#   - in a fuzz build (SHUTTERSCOPE_FUZZ=ON, clang): fuzz_<name>, a libFuzzer
#     executable (scripts/fuzz.sh runs them);
#   - in every test build: replay_<name>, the same code with a main that runs
#     each file of corpus/<name>/ once, registered as the ctest case
#     FuzzCorpus.<name>, so the committed corpus (seeds and every input that
#     once crashed) is replayed by CI with the normal compiler.
set(SS_FUZZ_TARGETS weights flo frames cli)
foreach(t IN LISTS SS_FUZZ_TARGETS)
  # ss_media: the module loader every executable links after ss_estimator.
  set(libs ss_estimator ss_media)
  if(t STREQUAL "cli")
    set(libs ss_cli ss_estimator ss_media)
  endif()
  if(SHUTTERSCOPE_FUZZ)
    add_executable(fuzz_${t} fuzz_${t}.cpp)
    target_include_directories(fuzz_${t} PRIVATE ${CMAKE_SOURCE_DIR})
    target_link_libraries(fuzz_${t} PRIVATE ${libs})
    target_link_options(fuzz_${t} PRIVATE -fsanitize=fuzzer)
  elseif(SHUTTERSCOPE_BUILD_TESTS)
    add_executable(replay_${t} fuzz_${t}.cpp replay_main.cpp)
    target_include_directories(replay_${t} PRIVATE ${CMAKE_SOURCE_DIR})
    target_link_libraries(replay_${t} PRIVATE ${libs})
    add_test(NAME FuzzCorpus.${t} COMMAND replay_${t} ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${t})
    # The OpenCV modules (estimator/input/media.h) are written to the build
    # root, not beside these executables.
    set_tests_properties(FuzzCorpus.${t} PROPERTIES TIMEOUT 300 ENVIRONMENT SHUTTERSCOPE_MODULE_DIR=${CMAKE_BINARY_DIR})
  endif()
endforeach()
# The weight files on which libhdf5 itself crashes or hangs, replayed as
# the tool meets them (the loader reads in a forked child: each must be
# BadWeights); the hang is stopped after 2 s instead of the default 30.
if(SHUTTERSCOPE_BUILD_TESTS AND NOT SHUTTERSCOPE_FUZZ)
  add_test(NAME FuzzCorpus.weights_hdf5_faults COMMAND replay_weights ${CMAKE_CURRENT_SOURCE_DIR}/known_hdf5_crashes)
  set_tests_properties(FuzzCorpus.weights_hdf5_faults PROPERTIES TIMEOUT 300
                       ENVIRONMENT "SHUTTERSCOPE_MODULE_DIR=${CMAKE_BINARY_DIR};SHUTTERSCOPE_HDF5_TIMEOUT_S=2")
endif()
