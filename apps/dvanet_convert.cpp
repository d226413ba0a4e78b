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
    "usage: dvanet_convert IN.ckpt OUT.safetensors [--fp16] [--maxdisp N] [--note TEXT]\n"
    "\n"
    "Converts a DVANet weights file (a torch.save(state_dict) checkpoint of the original code, or a\n"
    ".safetensors file) to .safetensors. The input is read by a restricted parser that never executes\n"
    "code; NaN or Inf weights are refused. The output is written atomically.\n"
    "\n"
    "  --fp16        store float tensors as float16 (int64 tensors stay int64). Lossy: for the\n"
    "                original checkpoint the disparity moves by 0.5 px on average (tests/test_convert)\n"
    "  --maxdisp N   record N (a multiple of 64) as the disparity range the model was made for: runs\n"
    "                without --maxdisp then use it (default: what IN records; 192 for a .ckpt)\n"
    "  --note TEXT   record a free-text note (metadata \"note\")\n"
    "  -h, --help    show this help\n"
    "\n"
    "The metadata of a .safetensors IN is carried over; `dvanet_cl --info -w OUT` prints it.\n"
    "\n"
    "Exit status: 0 on success, 2 on bad arguments or an unusable input file.\n";

}  // namespace

int main(int argc, char** argv) {
  std::vector<std::string> pos;
  bool fp16 = false;
  std::string maxdisp, note;
  bool has_note = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "-h" || a == "--help") {
      std::fputs(kUsage, stdout);
      return 0;
    }
    if (a == "--fp16") {
      fp16 = true;
    } else if (a == "--maxdisp" || a == "--note") {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "dvanet_convert: option %s needs a value\n", a.c_str());
        return 2;
      }
      (a == "--note" ? note : maxdisp) = argv[++i];
      if (a == "--note") has_note = true;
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
    dvanet::WeightMetadata meta;
    const dvanet::WeightMap w = dvanet::load_weights(pos[0], &meta);
    if (!maxdisp.empty()) {
      meta["maxdisp"] = maxdisp;
      try {
        dvanet::model_maxdisp(meta, pos[0]);
      } catch (const std::exception&) {
        std::fprintf(stderr, "dvanet_convert: --maxdisp %s: expected a positive multiple of 64, at most 1024\n",
                     dvanet::cli::one_line(maxdisp).c_str());
        return 2;
      }
    }
    if (has_note) meta["note"] = note;
    dvanet::save_safetensors(pos[1], w, fp16, meta);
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
