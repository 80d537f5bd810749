// The pictures `estimate --viz DIR` writes.
#pragma once
#include <string>
#include <vector>

#include "estimator/method/method.h"
#include "estimator/method/pipeline.h"
#include "models/interfaces.h"

namespace ss::viz {

// Into viz_dir (created): alpha_histogram.png, alpha_boxplot.png,
// alpha_timeline.png; and, for the pair whose alpha is nearest the clip's
// (earliest on ties; none without an estimate), patch_on_frame.png,
// flow.png, blur.png and patch_fields.png. That pair is read again from
// `input` and measured again with the same networks.
void write_estimate_viz(const std::string& viz_dir, const std::string& input, const std::vector<est::FrameRecord>& recs,
                        const est::Aggregate& agg, const est::MethodParams& method,
                        models::OpticalFlowModel& flow_model, est::BlurSource& blur_source);

}  // namespace ss::viz
