// dvanet_consumer: runs DVANet on a stereo pair through the installed library's public API only.
//
//   dvanet_consumer WEIGHTS LEFT.ppm RIGHT.ppm OUT.f32 [MAXDISP] [DEVICE]
//
// The views are binary PPM files (P6, 8-bit RGB), read here by a few lines of code so that the
// example needs no image library; OUT.f32 receives the left view's disparity, height x width
// little-endian float32, rows top to bottom. It prints the library version, the device and the
// disparity's size and mean. Exit codes: 2 bad input (dvanet::InputError), 3 device or runtime
// (dvanet::DeviceError), 1 anything else.
#include <cctype>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <stdexcept>
#include <string>

#include <dvanet/dvanet.hpp>

namespace {

// A binary PPM: "P6", width, height, maxval 255 (comments allowed in the header), then the pixels.
dvanet::ImageRGB8 read_ppm(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw dvanet::InputError(path + ": cannot open");
  auto token = [&]() {
    std::string t;
    char c;
    while (in.get(c)) {
      if (c == '#') {
        std::string rest;
        std::getline(in, rest);
      } else if (std::isspace(static_cast<unsigned char>(c))) {
        if (!t.empty()) break;
      } else {
        t += c;
      }
    }
    return t;
  };
  if (token() != "P6") throw dvanet::InputError(path + ": not a binary PPM (P6)");
  dvanet::ImageRGB8 img;
  try {
    img.width = std::stoi(token());
    img.height = std::stoi(token());
    if (std::stoi(token()) != 255) throw dvanet::InputError(path + ": maxval is not 255");
  } catch (const std::logic_error&) {
    throw dvanet::InputError(path + ": bad PPM header");
  }
  if (img.width <= 0 || img.height <= 0 || img.width > 16384 || img.height > 16384)
    throw dvanet::InputError(path + ": bad PPM size");
  img.data.resize(size_t(img.width) * img.height * 3);
  if (!in.read(reinterpret_cast<char*>(img.data.data()), std::streamsize(img.data.size())))
    throw dvanet::InputError(path + ": truncated pixel data");
  return img;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 5 || argc > 7) {
    std::cerr << "usage: dvanet_consumer WEIGHTS LEFT.ppm RIGHT.ppm OUT.f32 [MAXDISP] [DEVICE]\n";
    return 2;
  }
  try {
    dvanet::ModelOptions opt;
    opt.weights = argv[1];
    opt.maxdisp = argc > 5 ? std::stoi(argv[5]) : 0;  // 0: the model's own range
    opt.device = argc > 6 ? std::stoi(argv[6]) : 0;
    const dvanet::ImageRGB8 left = read_ppm(argv[2]), right = read_ppm(argv[3]);
    dvanet::Model model(opt);
    const dvanet::Outputs out = model.run(left, right);
    std::ofstream f(argv[4], std::ios::binary);
    f.write(reinterpret_cast<const char*>(out.disparity.data()), std::streamsize(out.disparity.size() * sizeof(float)));
    if (!f.flush()) throw dvanet::InputError(std::string(argv[4]) + ": cannot write");
    double sum = 0;
    for (float d : out.disparity) sum += d;
    std::printf("dvanet %s on %s: %dx%d disparity at maxdisp %d, mean %.4f px\n", dvanet::version(),
                model.device().name.c_str(), out.width, out.height, model.maxdisp(),
                sum / double(out.disparity.size()));
    return 0;
  } catch (const dvanet::InputError& e) {
    std::cerr << "dvanet_consumer: " << e.what() << "\n";
    return 2;
  } catch (const dvanet::DeviceError& e) {
    std::cerr << "dvanet_consumer: " << e.what() << "\n";
    return 3;
  } catch (const std::exception& e) {
    std::cerr << "dvanet_consumer: " << e.what() << "\n";
    return 1;
  }
}
