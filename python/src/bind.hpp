// Shared pieces of the Python extension module dvanet._dvanet (python/src/*.cpp).
#pragma once
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <cstddef>
#include <memory>
#include <string>
#include <vector>

namespace dvpy {

namespace nb = nanobind;

// Any CPU array (any dtype, any strides); the functions check dtype and shape themselves so that a
// wrong array gives dvanet.InputError naming the argument instead of a TypeError about overloads.
using AnyArray = nb::ndarray<nb::ro, nb::device::cpu>;

// A numpy array that owns `v` (moved; no copy) with the given shape.
template <class T>
nb::object to_numpy(std::vector<T>&& v, std::initializer_list<size_t> shape) {
  auto* owned = new std::vector<T>(std::move(v));
  nb::capsule owner(owned, [](void* p) noexcept { delete static_cast<std::vector<T>*>(p); });
  return nb::cast(nb::ndarray<nb::numpy, T>(owned->data(), shape, owner), nb::rv_policy::reference);
}

// A 2-D float array (float32, or any real dtype that Python has converted to float32 before) as a
// C-order copy; throws InputError naming `what` for another dtype or rank. *w, *h receive the size.
std::vector<float> float_image(const AnyArray& a, const std::string& what, int* w, int* h);

// Raised (as dvanet.BusyError) when one Model is entered from two threads at once.
struct BusyError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// A device index that no device has (dvanet.DeviceIndexError: an InputError and a DeviceError).
struct DeviceIndexError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

void bind_errors(nb::module_& m);    // errors.cpp: the exception translator
void bind_model(nb::module_& m);     // model.cpp: list_devices, Model
void bind_io(nb::module_& m);        // io.cpp: read_pfm, write_pfm, write_png16, read_image
void bind_metrics(nb::module_& m);   // metrics.cpp: metrics, wrde

}  // namespace dvpy
