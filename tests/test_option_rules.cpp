// The option table (estimator/cli/option_rules.h) against the real parser
// (build_app, as main() builds it) and the built executable.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <set>
#include <sstream>

#include "core/error.h"
#include "estimator/cli/cli.h"
#include "estimator/cli/option_rules.h"
#include "tests/test_env.h"

namespace fs = std::filesystem;
using namespace ss;
using ss::cli::OptionRule;
using ss::cli::Range;

namespace {

struct Parsed {};  // thrown once every check passed, before any command runs

// The outcome of parsing `args` (after "shutterscope"): "" when accepted,
// else the ParseError's message.
std::string parse(const std::vector<std::string>& args) {
  CLI::App app;
  cli::build_app(app);
  app.parse_complete_callback([] { throw Parsed{}; });
  std::vector<const char*> argv{"shutterscope"};
  for (const auto& a : args) argv.push_back(a.c_str());
  try {
    app.parse(int(argv.size()), argv.data());
  } catch (const Parsed&) {
    return "";
  } catch (const CLI::ParseError& e) {
    return std::string("error: ") + e.what();
  }
  return "error: parse returned without completing";
}

// Every subcommand of the real parser. `app` must outlive the result.
std::vector<CLI::App*> subcommands(CLI::App& app) {
  cli::build_app(app);
  return app.get_subcommands([](CLI::App*) { return true; });
}

bool numeric_type(const CLI::Option* o) {
  const std::string t = o->get_type_name();
  return t == "INT" || t == "UINT" || t == "FLOAT" || t == "NUMBER";
}

// Options that hold a number in a string, because "" means "not given".
const std::set<std::string> kNumbersInText{"--direction"};

bool has_rule_check(CLI::Option* o) {
  try {
    return o->get_validator(cli::kOptionRuleCheck) != nullptr;
  } catch (const CLI::OptionNotFound&) {
    return false;
  }
}

// The command line that reaches the parse-complete callback: every required
// positional and option given a placeholder.
std::vector<std::string> minimal_args(CLI::App* sub) {
  std::vector<std::string> a{sub->get_name()};
  for (const CLI::Option* o : sub->get_options()) {
    if (!o->get_required()) continue;
    if (!o->get_positional()) a.push_back(o->get_name());
    a.push_back("x");
  }
  return a;
}

// Written independently of option_rules.cpp's check: is v in r?
bool inside(const Range& r, double v) {
  return std::isfinite(v) && (r.lo_inclusive ? v >= r.lo : v > r.lo) && (r.hi_inclusive ? v <= r.hi : v < r.hi);
}

// A value the rule accepts, as text.
std::string value_inside(const Range& r) {
  double v = 0;
  if (std::isfinite(r.lo)) v = r.lo_inclusive ? r.lo : r.lo + (std::isfinite(r.hi) ? std::min(1.0, (r.hi - r.lo) / 2) : 1);
  if (!inside(r, v) && std::isfinite(r.hi)) v = r.hi_inclusive ? r.hi : r.hi - 1;
  std::ostringstream s;
  s << v;
  return s.str();
}

struct Case {
  std::string command, option;
  Range range;
};

std::vector<Case> every_numeric_option() {
  std::vector<Case> cases;
  CLI::App app;
  for (CLI::App* sub : subcommands(app))
    for (CLI::Option* o : sub->get_options())
      if (numeric_type(o) || kNumbersInText.count(o->get_name()))
        cases.push_back({sub->get_name(), o->get_name(), cli::option_rule(o->get_name(), sub->get_name()).range});
  return cases;
}

std::string lines_of(const std::string& s) { return std::to_string(std::count(s.begin(), s.end(), '\n')); }

}  // namespace

// Every number any subcommand takes goes through the table: its option
// carries the table's check, so no option can slip past with a hand-written
// (or no) rule.
TEST(OptionRules, EveryNumericOptionOfEveryCommandHasARow) {
  CLI::App app;
  int numeric = 0;
  for (CLI::App* sub : subcommands(app))
    for (CLI::Option* o : sub->get_options()) {
      if (!numeric_type(o) && !kNumbersInText.count(o->get_name())) continue;
      ++numeric;
      SCOPED_TRACE(sub->get_name() + " " + o->get_name());
      EXPECT_NO_THROW(cli::option_rule(o->get_name(), sub->get_name()));
      EXPECT_TRUE(has_rule_check(o)) << "registered with add_option, not add_number";
      EXPECT_NE(o->get_description().find(cli::range_text(cli::option_rule(o->get_name(), sub->get_name()).range)),
                std::string::npos)
          << "the help shows the range: " << o->get_description();
    }
  EXPECT_GT(numeric, 50);
}

// ...and every row is some command's option (no rule outlives its option).
TEST(OptionRules, EveryRowIsUsed) {
  CLI::App app;
  const auto subs = subcommands(app);
  for (const OptionRule& r : cli::kOptionRules) {
    bool used = false;
    for (CLI::App* sub : subs) {
      if (*r.command && sub->get_name() != r.command) continue;
      for (CLI::Option* o : sub->get_options()) used = used || o->get_name() == r.name;
    }
    EXPECT_TRUE(used) << r.name << " " << r.command;
  }
}

TEST(OptionRules, AnOptionWithoutARowIsAProgrammingError) {
  EXPECT_THROW(cli::option_rule("--no-such-option", "estimate"), std::logic_error);
  // blur --stride has its own row (px between samples); estimate's is the shared one.
  EXPECT_STREQ(cli::option_rule("--stride", "blur").command, "blur");
  EXPECT_STREQ(cli::option_rule("--stride", "estimate").command, "");
}

TEST(OptionRules, RangeText) {
  EXPECT_EQ(cli::range_text(cli::range::fps), "> 0 and <= 10000");
  EXPECT_EQ(cli::range_text(cli::range::iterations), "a whole number from 1 to 1000");
  EXPECT_EQ(cli::range_text(cli::range::positive_finite), "> 0 and finite");
  EXPECT_EQ(cli::range_text(cli::range::any_finite), "a finite number");
  EXPECT_EQ(cli::range_text(cli::range::patch_side), "a whole number >= 2");
}

// 0, -1, nan, +-inf and text, wherever out of range, through the real parser:
// a ParseError naming the option and its range; and a value inside parses.
TEST(OptionRules, EveryCommandRefusesOutOfRangeValuesAndAcceptsInRange) {
  const auto cases = every_numeric_option();
  ASSERT_FALSE(cases.empty());
  CLI::App app;
  std::map<std::string, std::vector<std::string>> base;
  for (CLI::App* sub : subcommands(app)) base[sub->get_name()] = minimal_args(sub);
  for (const Case& c : cases) {
    SCOPED_TRACE(c.command + " " + c.option);
    const std::string range = cli::range_text(c.range);
    for (const std::string bad : {"0", "-1", "nan", "inf", "-inf", "abc", "1.5"}) {
      const double v = std::strtod(bad.c_str(), nullptr);
      const bool refused = bad == "abc" || !inside(c.range, v) || (c.range.integer && bad == "1.5");
      if (!refused) continue;
      auto args = base[c.command];
      args.insert(args.end(), {c.option, bad});
      const std::string err = parse(args);
      EXPECT_NE(err.find(c.option + ": "), std::string::npos) << bad << ": " << err;
      EXPECT_NE(err.find("must be " + range), std::string::npos) << bad << ": " << err;
    }
    auto args = base[c.command];
    args.insert(args.end(), {c.option, value_inside(c.range)});
    EXPECT_EQ(parse(args), "") << value_inside(c.range);
  }
}

// The values the test suites and docs use stay accepted (defaults included).
TEST(OptionRules, SensibleValuesStayAccepted) {
  EXPECT_EQ(parse({"estimate", "x", "--fps", "29.97", "--patch", "30", "--max-angle", "5", "--start", "0",
                   "--max-frames", "0", "--threads", "0", "--corr-budget", "0.001", "--min-blur", "0"}),
            "");
  EXPECT_EQ(parse({"tamper", "x", "--expected-alpha", "1", "--exposure", "0.01", "--threshold", "8"}), "");
  EXPECT_EQ(parse({"blur", "x", "-o", "y", "--direction", "-30", "--tile", "0"}), "");
  EXPECT_EQ(parse({"eval", "x", "--patch-grid", "10,20,30", "--angle-grid", "3,5,7"}), "");
  EXPECT_EQ(parse({"synth", "x", "--alpha", "0", "--pan-x", "-4", "--zoom", "-0.01", "--seed", "18446744073709551615"}),
            "");
}

TEST(OptionRules, ListsAreCheckedElementByElement) {
  const std::string err = parse({"eval", "x", "--angle-grid", "3,nan,7"});
  EXPECT_NE(err.find("--angle-grid: nan is not finite: must be > 0 and < 90"), std::string::npos) << err;
}

TEST(OptionRules, NumbersPastTheTypeAreOutOfRangeNotUnconvertible) {
  const std::string err = parse({"estimate", "x", "--patch", "99999999999"});
  EXPECT_NE(err.find("--patch: 99999999999 is out of range: must be a whole number >= 2"), std::string::npos) << err;
}

namespace {

struct CliOnce {
  test::CliRun run;
  std::set<std::string> files_after;
};

// One run of the built executable in `dir`, the test's own scratch folder.
CliOnce run_in(const std::string& dir, const std::string& args) {
  CliOnce r;
  r.run = test::run_cli(args, dir);
  r.files_after = test::file_names_in(dir);
  return r;
}

void expect_usage_line(const CliOnce& r, const std::string& option) {
  EXPECT_EQ(r.run.rc, exit_code(ErrorKind::Usage)) << r.run.err;
  EXPECT_EQ(lines_of(r.run.err), "1") << r.run.err;
  EXPECT_NE(r.run.err.find(option + ": "), std::string::npos) << r.run.err;
  EXPECT_NE(r.run.err.find("must be"), std::string::npos) << r.run.err;
  EXPECT_EQ(r.run.out, "");
  EXPECT_TRUE(r.files_after.empty()) << *r.files_after.begin();  // no output, no temporary
}

}  // namespace

// End to end: exit 2, one line naming the option, nothing written. The clip
// does not exist: exit 2, not 3, shows the check runs before any input is read.
TEST(OptionRulesCli, EstimateFpsZero) {
  const std::string d = test::scratch_dir("option_rules");
  expect_usage_line(run_in(d, "estimate " + d + "/clip.avi --fps 0 --json " + d + "/r.json"), "--fps");
}

TEST(OptionRulesCli, EstimateFpsNan) {
  const std::string d = test::scratch_dir("option_rules");
  expect_usage_line(run_in(d, "estimate " + d + "/clip.avi --fps nan --csv " + d + "/r.csv"), "--fps");
}

TEST(OptionRulesCli, SynthFpsInf) {
  const std::string d = test::scratch_dir("option_rules");
  expect_usage_line(run_in(d, "synth " + d + "/clip --fps inf --frames 2 --width 32 --height 32"), "--fps");
}

TEST(OptionRulesCli, FlowItersZero) {
  const std::string d = test::scratch_dir("option_rules");
  expect_usage_line(run_in(d, "flow " + d + "/a.png " + d + "/b.png -o " + d + "/f.flo --iters 0"), "--iters");
}
