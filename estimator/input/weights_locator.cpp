#include "estimator/input/weights_locator.h"

#include <unistd.h>

#include <climits>
#include <cstdlib>
#include <filesystem>

#include "core/error.h"
#include "nn/weights.h"

namespace ss::io {

namespace fs = std::filesystem;

std::vector<std::string> weight_search_dirs() {
  std::vector<std::string> dirs;
  if (const char* d = std::getenv("SHUTTERSCOPE_WEIGHTS_DIR"); d && *d) dirs.emplace_back(d);
  if (const char* x = std::getenv("XDG_CACHE_HOME"); x && *x)
    dirs.push_back(std::string(x) + "/shutterscope/weights");
  else if (const char* h = std::getenv("HOME"); h && *h)
    dirs.push_back(std::string(h) + "/.cache/shutterscope/weights");
  char exe[PATH_MAX];
  const ssize_t n = readlink("/proc/self/exe", exe, sizeof exe - 1);
  if (n > 0) {
    exe[n] = 0;
    dirs.push_back((fs::path(exe).parent_path() / ".." / "share" / "shutterscope" / "weights").lexically_normal());
  }
  dirs.push_back(std::string(SS_SOURCE_DIR) + "/weights");
  return dirs;
}

std::string find_default_weights(models::ModelKind kind, const std::string& variant) {
  const std::string file_name = models::default_weights_file(kind, variant);
  std::string looked;
  for (const auto& d : weight_search_dirs()) {
    const fs::path p = fs::path(d) / file_name;
    std::error_code ec;
    if (fs::is_regular_file(p, ec)) return p.string();
    looked += (looked.empty() ? "" : ", ") + p.string();
  }
  throw Error(ErrorKind::InputMissing, "no default " + file_name + " found (looked in " + looked +
                                           "); run scripts/get-weights.sh or pass --weights FILE.h5");
}

void prefetch_weights(const std::string& given, models::ModelKind kind, const std::string& variant) {
  std::string path = given;
  if (path.empty()) {
    try {
      path = find_default_weights(kind, variant);
    } catch (const Error&) {
      return;
    }
  }
  nn::WeightStore::prefetch(path);
}

}  // namespace ss::io
