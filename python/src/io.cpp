// File I/O of the library: PFM (src/io/pfm.hpp), the 16-bit disparity PNG and image decoding
// (src/io/outputs.hpp, src/io/image.hpp), exactly as dvanet_cl reads and writes them.
#include <nanobind/stl/string.h>

#include "bind.hpp"
#include "dvanet/errors.hpp"
#include "io/image.hpp"
#include "io/outputs.hpp"
#include "io/pfm.hpp"

namespace dvpy {

std::vector<float> float_image(const AnyArray& a, const std::string& what, int* w, int* h) {
  if (a.dtype() != nb::dtype<float>())
    throw dvanet::InputError(what + ": float32 array expected (dtype code " + std::to_string(int(a.dtype().code)) +
                             ", " + std::to_string(a.dtype().bits) + " bits)");
  if (a.ndim() != 2)
    throw dvanet::InputError(what + ": " + std::to_string(a.ndim()) + "-D array; a 2-D HxW array expected");
  *h = int(a.shape(0));
  *w = int(a.shape(1));
  std::vector<float> v(size_t(*w) * size_t(*h));
  const float* p = static_cast<const float*>(a.data());
  for (int y = 0; y < *h; ++y)
    for (int x = 0; x < *w; ++x) v[size_t(y) * *w + x] = p[y * a.stride(0) + x * a.stride(1)];
  return v;
}

void bind_io(nb::module_& m) {
  m.def("read_pfm", [](const std::string& path) {
    dvanet::io::PfmImage im;
    {
      nb::gil_scoped_release nogil;
      im = dvanet::io::read_pfm(path);
    }
    const size_t h = size_t(im.height), w = size_t(im.width);
    if (im.channels == 1) return to_numpy(std::move(im.data), {h, w});
    return to_numpy(std::move(im.data), {h, w, size_t(im.channels)});
  });
  m.def("write_pfm", [](const std::string& path, const AnyArray& a) {
    int w, h;
    const std::vector<float> v = float_image(a, path, &w, &h);
    nb::gil_scoped_release nogil;
    dvanet::io::write_pfm(path, v, w, h);
  });
  m.def("write_png16", [](const std::string& path, const AnyArray& a) {
    int w, h;
    const std::vector<float> v = float_image(a, path, &w, &h);
    nb::gil_scoped_release nogil;
    dvanet::io::write_file_atomic(path, dvanet::io::encode_png16(dvanet::io::disparity_to_u16(v), w, h));
  });
  m.def("read_image", [](const std::string& path) {
    dvanet::ImageRGB8 im;
    {
      nb::gil_scoped_release nogil;
      im = dvanet::io::load_image_rgb8(path);
    }
    return to_numpy(std::move(im.data), {size_t(im.height), size_t(im.width), size_t(3)});
  });
}

}  // namespace dvpy
