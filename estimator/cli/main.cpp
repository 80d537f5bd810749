// Entry point: parses the command line (the setup is build_app, app.cpp), runs
// one subcommand, and turns every ss::Error into one line and its documented
// exit code: a finding (a verdict of the method, ss::Finding) on the console
// (stdout, unless an output streams there), a failure on stderr as
// "shutterscope: error: ...", an interrupt as "shutterscope: interrupted ...".
#include <iostream>
#include <new>

#include "core/error.h"
#include "estimator/cli/cli.h"
#include "estimator/input/interrupt.h"
#include "estimator/input/io.h"
#include "nn/hdf5_util.h"
#include "nn/heap.h"

int main(int argc, char** argv) {
  ss::nn::h5::skip_library_exit_cleanup();
  ss::io::install_interrupt_handlers();
  ss::nn::retain_freed_heap_memory();
  ss::nn::back_heap_with_huge_pages();
  CLI::App app;
  ss::cli::build_app(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    std::cerr << "shutterscope: error: " << e.what() << " (see --help)\n";
    return ss::exit_code(ss::ErrorKind::Usage);
  } catch (const ss::Finding& e) {
    ss::io::console() << "shutterscope: finding: " << e.what() << "\n";
    return ss::exit_code(e.kind());
  } catch (const ss::Error& e) {
    const bool stopped = e.kind() == ss::ErrorKind::Interrupted || e.kind() == ss::ErrorKind::Terminated;
    std::cerr << (stopped ? "shutterscope: " : "shutterscope: error: ") << e.what() << "\n";
    return ss::exit_code(e.kind());
  } catch (const std::bad_alloc&) {
    std::cerr << "shutterscope: error: out of memory (try --tile or --corr alternate)\n";
    return ss::exit_code(ss::ErrorKind::Internal);
  } catch (const std::exception& e) {
    std::cerr << "shutterscope: internal error: " << e.what() << "\n";
    return ss::exit_code(ss::ErrorKind::Internal);
  }
  return 0;
}
