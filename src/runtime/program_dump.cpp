// Settings::dump_programs (DVANET_DUMP_PROGRAMS=DIR, `dvanet_cl --dump-programs DIR`): the programs a
// Context built, each as the exact source string its driver was given, and plan.json, which lists
// per program file its build options, the kernels created from it, the layers that used each kernel
// and the work-groups it was launched with. With a device profile (DVANET_DEVICE_PROFILE) these are
// the programs that device's driver would compile; tools/gpu/compile_matrix.sh compiles them with the
// vendors' GPU compilers. Every file is written to a temporary name and renamed, so a dump is never
// left half-written.
#include <cstdio>
#include <fstream>
#include <map>
#include <set>
#include <string>

#include "runtime/context.hpp"
#include "runtime/embedded.hpp"
#include "runtime/program_cache.hpp"
#include "runtime/json_text.hpp"

namespace dvanet::rt {

namespace {

std::string jstr(const std::string& s) { return rt::json_string(s); }

template <class C>
std::string jlist(const C& items) {
  std::string o = "[";
  for (const auto& x : items) o += (o.size() > 1 ? ", " : "") + jstr(x);
  return o + "]";
}

void write_atomically(const std::string& path, const std::string& text) {
  const std::string tmp = path + ".tmp";
  {
    std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
    f << text;
    if (!f.flush()) {
      std::remove(tmp.c_str());
      throw DeviceError("program dump: cannot write " + tmp);
    }
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    std::remove(tmp.c_str());
    throw DeviceError("program dump: cannot rename " + tmp + " to " + path);
  }
}

}  // namespace

int Context::write_program_dump() const {
  const std::string& dir = settings_.dump_programs;
  if (dir.empty()) return 0;
  if (!mkdirs(dir)) throw DeviceError("program dump: cannot create the folder " + dir);
  // One file per (program, options): <program>-<hash of options and source>.cl.
  struct Prog {
    std::string program, options, file;
    std::map<std::string, const KernelUse*> kernels;
  };
  std::map<std::string, Prog> progs;  // key: program + '\n' + options
  for (const auto& kv : uses_) {
    const KernelUse& u = kv.second;
    Prog& p = progs[u.program + "\n" + u.options];
    p.program = u.program;
    p.options = u.options;
    p.kernels[u.kernel] = &u;
  }
  for (auto& kv : progs) {
    Prog& p = kv.second;
    auto it = embedded_sources().find(p.program);
    const std::string* src = it != embedded_sources().end() ? &it->second : nullptr;
    if (!src) {
      auto a = added_programs_.find(p.program);
      if (a == added_programs_.end()) continue;
      src = &a->second;
    }
    p.file = p.program + "-" + hex(fnv1a(p.options + "\n" + *src)).substr(0, 8) + ".cl";
    write_atomically(dir + "/" + p.file, *src);
  }
  std::string j = "{\n  \"device\": " + jstr(info_.name) + ",\n  \"platform\": " + jstr(info_.platform) +
                  ",\n  \"profile\": " + jstr(limits_.profile) + ",\n  \"precision\": " +
                  jstr(settings_.precision == Precision::FP16 ? "fp16" : "fp32") + ",\n  \"limits\": {\"local_mem\": " +
                  std::to_string(limits_.local_mem) + ", \"local_mem_dedicated\": " +
                  (limits_.local_mem_dedicated ? "true" : "false") +
                  ", \"max_work_group\": " + std::to_string(limits_.max_work_group) +
                  ", \"is_cpu\": " + (limits_.is_cpu ? "true" : "false") + "},\n  \"programs\": [";
  bool first = true;
  int files = 0;
  for (const auto& kv : progs) {
    const Prog& p = kv.second;
    if (p.file.empty()) continue;
    ++files;
    j += std::string(first ? "" : ",") + "\n    {\"file\": " + jstr(p.file) + ", \"program\": " + jstr(p.program) +
         ", \"options\": " + jstr(p.options) + ", \"kernels\": [";
    first = false;
    bool kfirst = true;
    for (const auto& k : p.kernels) {
      j += std::string(kfirst ? "" : ",") + "\n      {\"name\": " + jstr(k.first) +
           ", \"layers\": " + jlist(k.second->layers) + ", \"local_sizes\": " + jlist(k.second->local_sizes) + "}";
      kfirst = false;
    }
    j += "]}";
  }
  j += "\n  ]\n}\n";
  write_atomically(dir + "/plan.json", j);
  return files;
}

}  // namespace dvanet::rt
