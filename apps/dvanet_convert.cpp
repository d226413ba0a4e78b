// dvanet_convert: PyTorch checkpoint (or safetensors) -> .safetensors, optionally as float16.
#include <cstdio>
#include <cstring>
#include <exception>
#include <string>
#include <vector>

#include "cli_util.hpp"
#include "dvanet/errors.hpp"
#include "dvanet/weights.hpp"

namespace {

const char* kUsage =
    "usage: dvanet_convert IN.ckpt OUT.safetensors [--fp16]\n"
    "\n"
    "Converts a DVANet weights file (a torch.save(state_dict) checkpoint of the original code, or a\n"
    ".safetensors file) to .safetensors. The input is read by a restricted parser that never executes\n"
    "code; NaN or Inf weights are refused. The output is written atomically.\n"
    "\n"
    "  --fp16     store float tensors as float16 (int64 tensors stay int64)\n"
    "  -h, --help show this help\n"
    "\n"
    "Exit status: 0 on success, 2 on bad arguments or an unusable input file.\n";

}  // namespace

int main(int argc, char** argv) {
  std::vector<std::string> pos;
  bool fp16 = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "-h" || a == "--help") {
      std::fputs(kUsage, stdout);
      return 0;
    }
    if (a == "--fp16") {
      fp16 = true;
    } else if (a.size() > 1 && a[0] == '-') {
      std::fprintf(stderr, "dvanet_convert: unknown option '%s' (see --help)\n", dvanet::cli::one_line(a).c_str());
      return 2;
    } else {
      pos.push_back(a);
    }
  }
  if (pos.size() != 2) {
    std::fprintf(stderr, "dvanet_convert: expected IN and OUT, got %zu arguments (usage: dvanet_convert IN.ckpt "
                         "OUT.safetensors [--fp16])\n", pos.size());
    return 2;
  }
  try {
    const dvanet::WeightMap w = dvanet::load_weights(pos[0]);
    dvanet::save_safetensors(pos[1], w, fp16);
    size_t values = 0;
    for (const auto& kv : w) values += kv.second.f32.size() + kv.second.i64.size();
    std::printf("wrote %s: %zu tensors, %zu values, %s\n", pos[1].c_str(), w.size(), values,
                fp16 ? "float16" : "float32");
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "dvanet_convert: %s\n", dvanet::cli::one_line(e.what()).c_str());
    return 2;
  }
}
