// check(): every OpenCL status goes through it; and its fault injection (tests make the n-th call
// fail on purpose, through set_fault_injection() or Settings::fault_at).
#include <atomic>

#include "runtime/context.hpp"

namespace dvanet::rt {

namespace {
std::atomic<long> g_calls{0};
std::atomic<long> g_fault_at{0};
std::atomic<int> g_fault_status{CL_SUCCESS};
}  // namespace

void set_fault_injection(long n, cl_int status) {
  g_fault_status = status;
  g_fault_at = n <= 0 ? 0 : g_calls.load() + n;
}

long checked_calls() { return g_calls.load(); }

void check(cl_int status, const char* call, const std::string& where) {
  const long n = ++g_calls;
  const long at = g_fault_at.load();
  if (at != 0 && n == at) {
    g_fault_at = 0;
    status = g_fault_status.load();
  }
  if (status != CL_SUCCESS) throw ClError(call, status, where);
}

}  // namespace dvanet::rt
