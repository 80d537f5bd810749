// The checks behind the option table (option_rules.h).
#include "estimator/cli/option_rules.h"

#include <cmath>
#include <cstdlib>
#include <stdexcept>

namespace ss::cli {
namespace {

// %g without a trailing exponent for the bounds the table uses (0, 90, 10000).
std::string num(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.10g", v);
  return b;
}

std::string bound_text(const char* op_incl, const char* op_excl, bool inclusive, double v) {
  return std::string(inclusive ? op_incl : op_excl) + " " + num(v);
}

// "12", "-3", "+4": what CLI11 converts to an integer without surprises
// (it would read "1e3" or "1.5" as a conversion error, naming no range).
bool integer_syntax(const std::string& s) {
  size_t i = s.size() > 1 && (s[0] == '-' || s[0] == '+') ? 1 : 0;
  if (i == s.size()) return false;
  for (; i < s.size(); ++i)
    if (s[i] < '0' || s[i] > '9') return false;
  return true;
}

bool in_range(const Range& r, double v) {
  const bool lo_ok = r.lo_inclusive ? v >= r.lo : v > r.lo;
  const bool hi_ok = r.hi_inclusive ? v <= r.hi : v < r.hi;
  return lo_ok && hi_ok;
}

// The value as a double; false when the whole string is not one number.
bool parse_double(const std::string& s, double& v) {
  if (s.empty()) return false;
  char* end = nullptr;
  v = std::strtod(s.c_str(), &end);
  return end == s.c_str() + s.size();
}

}  // namespace

const OptionRule& option_rule(const std::string& name, const std::string& command) {
  const OptionRule* shared = nullptr;
  for (const OptionRule& r : kOptionRules) {
    if (name != r.name) continue;
    if (command == r.command) return r;
    if (std::string(r.command).empty()) shared = &r;
  }
  if (!shared)
    throw std::logic_error(command + " " + name + ": a numeric option without a row in estimator/cli/option_rules.h");
  return *shared;
}

std::string range_text(const Range& r) {
  const bool lo = std::isfinite(r.lo), hi = std::isfinite(r.hi);
  std::string t = r.integer ? "a whole number " : "";
  if (lo && hi && r.lo_inclusive && r.hi_inclusive) return t + "from " + num(r.lo) + " to " + num(r.hi);
  if (lo && hi) return t + bound_text(">=", ">", r.lo_inclusive, r.lo) + " and " + bound_text("<=", "<", r.hi_inclusive, r.hi);
  if (lo) return t + bound_text(">=", ">", r.lo_inclusive, r.lo) + (r.integer ? "" : " and finite");
  if (hi) return t + bound_text("<=", "<", r.hi_inclusive, r.hi) + (r.integer ? "" : " and finite");
  return r.integer ? "a whole number" : "a finite number";
}

std::string check_number(const Range& r, const std::string& value, double type_max) {
  const std::string must = ": must be " + range_text(r);
  double v = 0;
  if (!parse_double(value, v)) return "'" + value + "' is not a number" + must;
  if (!std::isfinite(v)) return value + " is not finite" + must;
  if (r.integer && !integer_syntax(value)) return value + " is not a whole number in digits" + must;
  if (!in_range(r, v)) return value + " is out of range" + must;
  if (v > type_max) return value + " is out of range" + must + " and <= " + num(type_max);
  return "";
}

CLI::Validator rule_check(const Range& r, double type_max) {
  // No description: the help text carries the range (add_number), and the
  // type column stays INT/FLOAT, which the table's test reads.
  CLI::Validator v([r, type_max](std::string& s) { return check_number(r, s, type_max); }, "", kOptionRuleCheck);
  return v;
}

}  // namespace ss::cli
