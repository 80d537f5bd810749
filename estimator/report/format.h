// One printf-style number for human-readable text (reports, warnings).
#pragma once
#include <cstdio>
#include <string>

namespace ss::est {

// format: one printf conversion for a double, e.g. "%.2f".
inline std::string format_number(const char* format, double value) {
  char buf[64];
  std::snprintf(buf, sizeof buf, format, value);
  return buf;
}

}  // namespace ss::est
