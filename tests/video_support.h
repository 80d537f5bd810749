// Whether this build reads and writes video files (SHUTTERSCOPE_VIDEO, and
// not SHUTTERSCOPE_STATIC); CMake defines SS_TESTS_HAVE_VIDEO=0 where not.
#pragma once
#ifndef SS_TESTS_HAVE_VIDEO
#define SS_TESTS_HAVE_VIDEO 1
#endif
// A test that reads or writes a video file skips in a build without video.
#define SS_REQUIRE_VIDEO()                                                                            \
  do {                                                                                                \
    if (!SS_TESTS_HAVE_VIDEO) GTEST_SKIP() << "built without video support (SHUTTERSCOPE_VIDEO=OFF)"; \
  } while (0)
