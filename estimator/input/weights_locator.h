// Finds the default weight file for a network when --weights is not given.
// Search order (first hit wins), documented in README.md:
//   1. $SHUTTERSCOPE_WEIGHTS_DIR/<file>
//   2. $XDG_CACHE_HOME/shutterscope/weights/<file> (default ~/.cache/shutterscope/weights)
//   3. <dir of the executable>/../share/shutterscope/weights/<file>
//   4. <source tree>/weights/<file>  (the committed blur weights; scripts/get-weights.sh
//      converts the RAFT checkpoints there)
// <file> is raft-small.h5, raft-large.h5 or blurnet.h5.
#pragma once
#include <string>
#include <vector>

namespace ss::io {

std::vector<std::string> weight_search_dirs();
// Throws Error(InputMissing) listing every place it looked.
std::string find_default_weights(const std::string& file_name);

}  // namespace ss::io
