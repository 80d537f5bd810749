// README.md's "Exit codes" table against core/error.h's ErrorKind, both read
// from the source tree at test time: the documented codes are exactly the
// codes the program can exit with.
#include <gtest/gtest.h>

#include <filesystem>
#include <map>
#include <regex>
#include <set>
#include <sstream>

#include "core/error.h"
#include "tests/test_env.h"

namespace fs = std::filesystem;
using namespace ss;

namespace {

std::string source_file(const std::string& rel) {
  return test::read_file((fs::path(test::source_dir()) / rel).string());
}

// The codes of the "| code | meaning |" rows under "### Exit codes".
std::set<int> readme_exit_codes() {
  const std::string md = source_file("README.md");
  const size_t at = md.find("### Exit codes");
  std::set<int> codes;
  if (at == std::string::npos) return codes;
  std::istringstream in(md.substr(at));
  std::string line;
  std::getline(in, line);
  const std::regex row(R"(^\|\s*(\d+)\s*\|)");
  bool in_table = false;
  while (std::getline(in, line)) {
    std::smatch m;
    if (line.rfind("|", 0) == 0) in_table = true;
    else if (in_table) break;  // the first line after the table ends it
    if (std::regex_search(line, m, row)) codes.insert(std::stoi(m[1]));
  }
  return codes;
}

// Name -> value of every `Name = N,` in enum class ErrorKind.
std::map<std::string, int> error_kinds() {
  const std::string h = source_file("core/error.h");
  const size_t b = h.find("enum class ErrorKind {"), e = h.find("};", b);
  std::map<std::string, int> kinds;
  if (b == std::string::npos || e == std::string::npos) return kinds;
  const std::string body = h.substr(b, e - b);
  const std::regex entry(R"((\w+)\s*=\s*(\d+)\s*,)");
  for (std::sregex_iterator it(body.begin(), body.end(), entry), end; it != end; ++it)
    kinds[(*it)[1]] = std::stoi((*it)[2]);
  return kinds;
}

}  // namespace

TEST(DocsExitCodes, ReadmeTableMatchesErrorKind) {
  const std::set<int> readme = readme_exit_codes();
  const std::map<std::string, int> kinds = error_kinds();
  ASSERT_FALSE(readme.empty()) << "no table under README.md's ### Exit codes";
  ASSERT_GE(kinds.size(), 12u) << "cannot read core/error.h's ErrorKind";
  std::set<int> code{0};  // success: no ErrorKind
  for (const auto& [name, value] : kinds) {
    code.insert(value);
    EXPECT_TRUE(readme.count(value)) << "README.md has no row for " << name << " = " << value;
  }
  EXPECT_EQ(readme, code);
  // The parse read the enum the program uses.
  EXPECT_EQ(kinds.at("Interrupted"), exit_code(ErrorKind::Interrupted));
  EXPECT_EQ(kinds.at("Terminated"), exit_code(ErrorKind::Terminated));
  EXPECT_EQ(kinds.at("Usage"), exit_code(ErrorKind::Usage));
}
