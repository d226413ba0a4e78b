#define DOCTEST_CONFIG_IMPLEMENT_WITH_MAIN
#include <doctest/doctest.h>

#include <functional>
#include <vector>

// dvt::at_run_end (test_util.hpp): what the test processes' OpenCL contexts register to be released
// when the doctest run ends, before main() returns. Under oclgrind 21.10 an OpenCL release from a
// static destructor at exit corrupts the heap (its runtime's per-thread state is gone by then; the
// abort, "corrupted double-linked list", comes in clReleaseProgram -> LLVM's Module destructor), so
// no test process leaves a context to the static destructors.
namespace dvt {
static std::vector<std::function<void()>>& run_end_actions() {
  static std::vector<std::function<void()>> a;
  return a;
}
void at_run_end(std::function<void()> f) { run_end_actions().push_back(std::move(f)); }
}  // namespace dvt

namespace {
struct RunEnd : doctest::IReporter {
  explicit RunEnd(const doctest::ContextOptions&) {}
  void report_query(const doctest::QueryData&) override {}
  void test_run_start() override {}
  void test_run_end(const doctest::TestRunStats&) override {
    auto& a = dvt::run_end_actions();
    for (auto it = a.rbegin(); it != a.rend(); ++it) (*it)();  // the last registered first
    a.clear();
  }
  void test_case_start(const doctest::TestCaseData&) override {}
  void test_case_reenter(const doctest::TestCaseData&) override {}
  void test_case_end(const doctest::CurrentTestCaseStats&) override {}
  void test_case_exception(const doctest::TestCaseException&) override {}
  void subcase_start(const doctest::SubcaseSignature&) override {}
  void subcase_end() override {}
  void log_assert(const doctest::AssertData&) override {}
  void log_message(const doctest::MessageData&) override {}
  void test_case_skipped(const doctest::TestCaseData&) override {}
};
}  // namespace
DOCTEST_REGISTER_LISTENER("run_end_actions", 1, RunEnd);
