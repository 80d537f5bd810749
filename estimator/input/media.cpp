#include "estimator/input/media.h"

#include <dlfcn.h>
#include <unistd.h>

#include <climits>
#include <cstdlib>
#include <mutex>

#include "core/error.h"

// Set by CMake per build variant (SHUTTERSCOPE_VIDEO, SHUTTERSCOPE_STATIC).
#ifndef SS_WITH_VIDEO_MODULE
#define SS_WITH_VIDEO_MODULE 1
#endif
#ifndef SS_WITH_IMGCODECS_MODULE
#define SS_WITH_IMGCODECS_MODULE 1
#endif
// 1: the drawing code is linked into the executable (the static build).
#ifndef SS_DRAW_LINKED
#define SS_DRAW_LINKED 0
#endif

#if SS_DRAW_LINKED
extern "C" const void* ss_draw_module(int abi);  // estimator/input/modules/draw_module.cpp
#endif

namespace ss::media {

namespace {

[[maybe_unused]] std::string executable_dir() {
  char buf[PATH_MAX];
  const ssize_t n = readlink("/proc/self/exe", buf, sizeof buf - 1);
  if (n <= 0) return ".";
  std::string p(buf, size_t(n));
  const size_t slash = p.find_last_of('/');
  return slash == std::string::npos ? "." : p.substr(0, slash);
}

// dlopen()s the module and asks it for its table. `what` names the support
// in the message ("video support", "image codecs").
[[maybe_unused]] const void* load(const char* file, const char* entry, const char* what) {
  std::vector<std::string> dirs;
  if (const char* d = std::getenv("SHUTTERSCOPE_MODULE_DIR"); d && *d) {
    dirs.push_back(d);
  } else {
    const std::string exe = executable_dir();
    dirs = {exe, exe + "/../lib/shutterscope"};
  }
  std::string why;
  for (const auto& dir : dirs) {
    const std::string path = dir + "/" + file;
    if (access(path.c_str(), F_OK) != 0) continue;
    // RTLD_LOCAL: the module's OpenCV libraries stay out of the global
    // namespace; RTLD_NOW: a missing library fails here, not mid-run.
    void* h = dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL);
    if (!h) {
      const char* e = dlerror();
      why = e ? e : "dlopen failed";
      break;  // the file is there and broken: a later copy would hide that
    }
    using Entry = const void* (*)(int);
    auto fn = reinterpret_cast<Entry>(dlsym(h, entry));
    const void* api = fn ? fn(kModuleAbi) : nullptr;
    if (!api) {
      why = path + " is from another build (no " + entry + " for ABI " + std::to_string(kModuleAbi) + ")";
      break;
    }
    return api;  // never dlclose()d: its code backs objects until exit
  }
  if (why.empty()) {
    why = std::string(file) + " not found in";
    for (const auto& d : dirs) why += " " + d;
  }
  throw Error(ErrorKind::InputMissing, std::string(what) + " is unavailable: " + why);
}

}  // namespace

bool built_with_video() { return SS_WITH_VIDEO_MODULE; }
bool built_with_imgcodecs() { return SS_WITH_IMGCODECS_MODULE; }

const ImageModuleApi& image_module() {
#if SS_WITH_IMGCODECS_MODULE
  static std::once_flag once;
  static const ImageModuleApi* api = nullptr;
  std::call_once(once, [] {
    api = static_cast<const ImageModuleApi*>(
        load("libshutterscope_imgcodecs.so", "ss_imgcodecs_module", "OpenCV's image codecs (needed for this format)"));
  });
  return *api;
#else
  throw Error(ErrorKind::Unsupported,
              "built without OpenCV's image codecs (SHUTTERSCOPE_STATIC): only PNG and binary PPM/PGM are read and written");
#endif
}

const VideoModuleApi& video_module() {
#if SS_WITH_VIDEO_MODULE
  static std::once_flag once;
  static const VideoModuleApi* api = nullptr;
  std::call_once(once, [] {
    api = static_cast<const VideoModuleApi*>(load("libshutterscope_video.so", "ss_video_module", "video support"));
  });
  return *api;
#else
  throw Error(ErrorKind::Unsupported,
              "built without video support (SHUTTERSCOPE_VIDEO=OFF or SHUTTERSCOPE_STATIC=ON): give a folder of PNG or PPM frames instead");
#endif
}

const DrawModuleApi& draw_module() {
  static std::once_flag once;
  static const DrawModuleApi* api = nullptr;
  std::call_once(once, [] {
#if SS_DRAW_LINKED
    api = static_cast<const DrawModuleApi*>(ss_draw_module(kModuleAbi));
#else
    api = static_cast<const DrawModuleApi*>(load("libshutterscope_draw.so", "ss_draw_module", "drawing (OpenCV imgproc)"));
#endif
  });
  return *api;
}

}  // namespace ss::media
