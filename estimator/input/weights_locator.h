// Finds the default weight file for a network when --weights is not given.
// Search order (first hit wins), documented in README.md:
//   1. $SHUTTERSCOPE_WEIGHTS_DIR/<file>
//   2. $XDG_CACHE_HOME/shutterscope/weights/<file> (default ~/.cache/shutterscope/weights)
//   3. <dir of the executable>/../share/shutterscope/weights/<file>
//   4. <source tree>/weights/<file>  (the committed blur weights; scripts/get-weights.sh
//      converts the RAFT checkpoints there)
// <file> is the model's default file name in the model registry
// (models/registry.cpp), the one table of them.
#pragma once
#include <string>
#include <vector>

#include "models/interfaces.h"

namespace ss::io {

std::vector<std::string> weight_search_dirs();
// The default weight file of the first registered model of `kind` (with
// `variant`, when given; models::default_weights_file). Throws
// Error(InputMissing) listing every place it looked.
std::string find_default_weights(models::ModelKind kind, const std::string& variant = "");

// Starts reading `given` (or, when it is empty, the default file, if there
// is one) in a child process now (nn::WeightStore::prefetch), so that it
// reads while the caller decodes its input. Never throws: a missing file,
// like every other problem, is reported by the load that follows, after the
// input's own errors, as before.
void prefetch_weights(const std::string& given, models::ModelKind kind, const std::string& variant = "");

}  // namespace ss::io
