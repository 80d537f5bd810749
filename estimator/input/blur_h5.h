// The blur command's output file: a blur field as HDF5 (the layout
// weights-tools/ and the tests read).
#pragma once
#include <string>
#include <utility>
#include <vector>

#include "models/interfaces.h"
#include "nn/tensor.h"

namespace ss::io {

// Datasets "blur" (H, W, 2: kx, ky px), "confidence" (H, W) and, when given,
// "length" (H, W, the flow-guided source's length along the flow); string
// attributes `attrs`. Written atomically (write_atomically); failures throw
// Error(OutputFailed).
void write_blur_h5(const std::string& path, const models::BlurField& f, const nn::Tensor* length,
                   const std::vector<std::pair<std::string, std::string>>& attrs);

}  // namespace ss::io
