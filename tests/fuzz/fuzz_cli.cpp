// Fuzz target: the command-line parser (estimator/cli: build_app, every
// subcommand's options and checks, CLI11). The input is the argument list,
// one argument per line. The parser is the executable's own (build_app);
// a callback that runs after every check and requirement, and before any
// command, stops each parse there, so no command runs. A parse must end in
// exactly one of: accepted, help or version asked for, or CLI::ParseError
// (main's exit 2); any other exception would reach main as an internal
// error (exit 1), and is a bug.
#include <string>
#include <vector>

#include "estimator/cli/cli.h"
#include "tests/fuzz/fuzz_util.h"

namespace {

struct Parsed {};  // thrown by the parse-complete callback: every check passed

constexpr size_t kMaxArgs = 64;

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  std::vector<std::string> args{"shutterscope"};
  std::string cur;
  for (size_t i = 0; i < size && args.size() < kMaxArgs; ++i) {
    if (data[i] == '\n') {
      args.push_back(cur);
      cur.clear();
    } else {
      cur.push_back(char(data[i]));
    }
  }
  if (!cur.empty() && args.size() < kMaxArgs) args.push_back(cur);
  std::vector<const char*> argv;
  for (const auto& a : args) argv.push_back(a.c_str());

  CLI::App app;
  ss::cli::build_app(app);
  app.parse_complete_callback([] { throw Parsed{}; });
  try {
    app.parse(int(argv.size()), argv.data());
    SS_FUZZ_CHECK(false, "parse returned without reaching the parse-complete callback");
  } catch (const Parsed&) {
    // Accepted: exactly one subcommand was chosen (require_subcommand(1, 1)).
    SS_FUZZ_CHECK(app.get_subcommands().size() == 1, "%zu subcommands accepted", app.get_subcommands().size());
  } catch (const CLI::CallForHelp&) {
    (void)app.help();  // what main prints: the formatter must cope with whatever was parsed
  } catch (const CLI::CallForAllHelp&) {
    (void)app.help("", CLI::AppFormatMode::All);
  } catch (const CLI::CallForVersion&) {
  } catch (const CLI::ParseError& e) {
    SS_FUZZ_CHECK(e.get_exit_code() != 0, "a parse error with exit code 0: %s", e.what());
  }
  return 0;
}
