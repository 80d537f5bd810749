// Charts for `estimate --viz`, drawn with OpenCV's primitives (lines, text):
// axes with round-number ticks and labels, so a user can read values off them.
#pragma once
#include <optional>
#include <string>
#include <vector>

#include "core/image.h"

namespace ss::viz {

// Round-number tick positions covering [lo, hi] (about `target` of them).
std::vector<double> nice_ticks(double lo, double hi, int target = 6, bool integer = false);

// Histogram of values over [0, x_max] (x_max <= 0: from the data), with the
// median drawn as a line and, when given, the true value as a dashed line.
ss::RgbImage histogram_chart(const std::vector<double>& values, const std::string& title,
                                 const std::string& x_label, std::optional<double> marker = std::nullopt);

// Horizontal box plot: quartiles box, median bar, whiskers at the most extreme
// values within 1.5 IQR, points beyond them drawn individually.
ss::RgbImage box_chart(const std::vector<double>& values, const std::string& title, const std::string& x_label);

// A stretch of frames [first, last] drawn on a timeline: shaded (red when
// flagged, else not shaded), its level as a horizontal bar, its label above.
struct TimelineSpan {
  double first = 0, last = 0;
  std::optional<double> level;
  std::string label;
  bool flagged = false;
};

// Per-frame values over frame index; frames without a value are marked by a
// small cross on the x axis. `band` (lo, hi) shades an interval; `median` is
// drawn as a line labelled `median_label`.
ss::RgbImage timeline_chart(const std::vector<int64_t>& frames, const std::vector<std::optional<double>>& values,
                                const std::string& title, const std::string& y_label,
                                std::optional<double> median = std::nullopt,
                                std::optional<std::pair<double, double>> band = std::nullopt,
                                const std::vector<TimelineSpan>& spans = {}, const std::string& median_label = "median");

// a above b (the narrower one padded with white on the right).
ss::RgbImage stacked(const ss::RgbImage& a, const ss::RgbImage& b);

}  // namespace ss::viz
