// The one table of numeric option rules: every number any subcommand takes,
// with its range and finiteness declared once. add_number() registers an
// option through it, so CLI11 itself refuses NaN, +-inf, non-numbers and
// out-of-range values with one line naming the option and its range
// (main.cpp: exit 2, before any compute or output). The table, not each
// command, owns the rule, so an option every command shares cannot drift
// from one command to the next (issue "Outputs that never lie", point 3).
#pragma once
#include <CLI/CLI.hpp>
#include <limits>
#include <string>
#include <type_traits>
#include <vector>

namespace ss::cli {

// A closed, open or unbounded interval of the real line, optionally of whole
// numbers. Every range is finite-only: NaN and +-inf are always refused.
struct Range {
  double lo = -std::numeric_limits<double>::infinity();
  double hi = std::numeric_limits<double>::infinity();
  bool lo_inclusive = true;
  bool hi_inclusive = true;
  bool integer = false;
};

namespace range {
inline constexpr double kInf = std::numeric_limits<double>::infinity();
inline constexpr Range any_finite{-kInf, kInf, true, true, false};
inline constexpr Range positive_finite{0, kInf, false, true, false};
inline constexpr Range non_negative_finite{0, kInf, true, true, false};
inline constexpr Range count_from_0{0, kInf, true, true, true};  // 0 usually means "off" or "all"
inline constexpr Range count_from_1{1, kInf, true, true, true};
// The ranges more than one row uses, so that the same quantity under two
// names (--patch / --patch-grid) cannot get two rules.
inline constexpr Range fps{0, 10000, false, true, false};
inline constexpr Range fraction{0, 1, false, true, false};       // an exposure fraction alpha, 0 < a <= 1
inline constexpr Range patch_side{2, kInf, true, true, true};    // D: a 1 px patch has no neighbourhood to pool
// phi: the method's test is "angle(K, f) < phi"; 90 would accept every pair
// and check_method_options/check_eval_options refuse it, so the range is open.
inline constexpr Range angle_phi{0, 90, false, false, false};
inline constexpr Range iterations{1, 1000, true, true, true};
}  // namespace range

// One row: the option, where it applies, its range. `command` "" means every
// subcommand that has the option; a named command gives that command its own
// row where the same name means another quantity there (the row says why).
struct OptionRule {
  const char* name;
  const char* command;
  Range range;
};

// clang-format off
inline constexpr OptionRule kOptionRules[] = {
    // Shared by every compute command (app.cpp).
    {"--threads", "", range::count_from_0},          // 0: all cores
    {"--iters", "", range::iterations},
    {"--corr-budget", "", range::positive_finite},   // MiB
    {"--trace-pairs", "", range::count_from_1},
    // Frame selection (estimate, tamper, eval).
    {"--start", "", range::count_from_0},
    {"--stride", "", range::count_from_1},           // every S-th pair
    {"--max-frames", "", range::count_from_0},       // 0: all (the documented default)
    // blur --stride is px between length samples (estimate's --sample-stride),
    // not a pair stride: another quantity, so its own row.
    {"--stride", "blur", range::count_from_1},
    {"--tile", "", range::count_from_0},             // 0: whole frame; 1-143 the blur net refuses itself
    {"--direction", "", range::any_finite},          // degrees; every direction is some direction
    // The method (estimate, tamper, eval).
    {"--fps", "", range::fps},                       // estimate, tamper and synth: frames per second
    {"--patch", "", range::patch_side},
    {"--patch-grid", "", range::patch_side},
    {"--max-angle", "", range::angle_phi},
    {"--angle-grid", "", range::angle_phi},
    {"--patches", "", range::count_from_1},
    {"--min-blur", "", range::non_negative_finite},  // px
    {"--min-anisotropy", "", range::non_negative_finite},
    {"--min-resolved-blur", "", range::non_negative_finite},
    {"--across-probes", "", range::count_from_0},
    {"--motion-points", "", range::count_from_0},
    {"--sample-stride", "", range::count_from_1},
    {"--max-samples", "", range::count_from_0},      // 0: no limit
    {"--clips-per-subset", "", range::count_from_0}, // 0: all
    // tamper.
    {"--expected-alpha", "", range::fraction},
    {"--exposure", "", range::positive_finite},      // seconds
    {"--threshold", "", range::positive_finite},     // standard errors; 0 would split at any difference
    {"--min-points", "", {2, range::kInf, true, true, true}},  // a median and a spread need two
    // batch.
    {"--timeout", "", range::non_negative_finite},   // seconds per clip; 0: no limit
    // synth (SynthRenderer's own limits, now refused at parse time).
    {"--width", "", {8, 8192, true, true, true}},
    {"--height", "", {8, 8192, true, true, true}},
    {"--frames", "", {1, 100000, true, true, true}},
    // synth --alpha 0 renders sharp frames (a no-blur clip), which estimate's
    // "insufficient blur" needs, so unlike an estimated alpha 0 is allowed.
    {"--alpha", "", {0, 1, true, true, false}},
    {"--seed", "", range::count_from_0},
    {"--pan-x", "", range::any_finite},              // px/frame, either way
    {"--pan-y", "", range::any_finite},
    {"--accel", "", range::any_finite},
    {"--zoom", "", range::any_finite},               // log scale: < 0 zooms out
    {"--rotation", "", range::any_finite},           // degrees per frame, either way
    {"--objects", "", range::count_from_0},
    {"--object-speed", "", range::non_negative_finite},  // the direction is random: a speed, not a velocity
    {"--full-well", "", range::positive_finite},     // electrons; noise divides by it
    {"--read-noise", "", range::non_negative_finite},
    {"--drop", "", range::count_from_1},
    {"--duplicate", "", range::count_from_0},
    {"--delete-factor", "", range::count_from_1},
    {"--delete-from", "", range::count_from_0},
    {"--delete-to", "", range::count_from_0},
    {"--insert-blended", "", range::count_from_0},
    {"--duplicate-from", "", range::count_from_0},
    {"--duplicate-to", "", range::count_from_0},
    {"--interpolate", "", {1, 16, true, true, true}},
    {"--interpolate-from", "", range::count_from_0},
    {"--interpolate-to", "", range::count_from_0},
    // synth's camera-real options.
    {"--shake", "", range::non_negative_finite},     // px, amplitude per axis
    {"--rolling-shutter", "", {0, 1, true, true, false}},  // readout / frame interval; 0: global shutter
    {"--denoise", "", {0, 1, true, true, false}},    // blend weight towards the bilateral filter
    {"--sharpen", "", {0, 10, true, true, false}},   // unsharp-mask gain
    {"--crf", "", {0, 51, true, true, true}},        // x264/x265's own CRF scale
};
// clang-format on

// The row for `name` in `command`: the command's own row, else the shared
// one. An option without a row is a programming error: std::logic_error.
const OptionRule& option_rule(const std::string& name, const std::string& command);

// "> 0 and <= 10000", "a whole number from 1 to 1000", "a finite number".
std::string range_text(const Range& r);

// "" when `value` is a number in r (and <= type_max); else why not, e.g.
// "0 is out of range: must be > 0 and <= 10000".
std::string check_number(const Range& r, const std::string& value, double type_max);

// The name add_number gives its CLI11 check (tests look for it).
inline constexpr const char* kOptionRuleCheck = "option-rule";

// The CLI11 check of a rule, for a target type whose largest value is type_max.
CLI::Validator rule_check(const Range& r, double type_max);

// add_option(name, var, help + range) with the table's check. T is any
// number, a vector of numbers, or a std::string that holds one (--direction,
// whose "" means "not given").
template <typename T>
struct NumberOf {
  using type = T;
};
template <typename T>
struct NumberOf<std::vector<T>> {
  using type = T;
};

template <typename T>
CLI::Option* add_number(CLI::App* cmd, const std::string& name, T& var, const std::string& help) {
  using N = typename NumberOf<T>::type;
  const Range& r = option_rule(name, cmd->get_name()).range;
  // Past the target type's largest value CLI11 could only say "could not convert".
  double type_max = std::numeric_limits<double>::max();
  if constexpr (std::is_arithmetic_v<N>) type_max = double(std::numeric_limits<N>::max());
  return cmd->add_option(name, var, help + " [" + range_text(r) + "]")->check(rule_check(r, type_max));
}

}  // namespace ss::cli
