// C++ exceptions -> the Python hierarchy of dvanet/_errors.py, with the C++ message unchanged.
//   dvanet::ClError -> ClError (.call, .status, .status_name, .where); BuildError (.log);
//   DeviceLimitError; DeviceError; WeightsError; InputError; io::OutputError -> OutputError;
//   dvanet::Error -> Error; DeviceIndexError (Model(device=N) without device N); BusyError (one Model in two threads) -> BusyError; cv::Exception -> Error.
#include <opencv2/core.hpp>

#include <nanobind/stl/string.h>

#include "bind.hpp"
#include "dvanet/errors.hpp"
#include "io/outputs.hpp"

namespace dvpy {
namespace {

PyObject* g_cls[11];  // the classes, looked up once (references kept for the process's lifetime)
enum { kError, kInput, kWeights, kDevice, kCl, kBuild, kLimit, kOutput, kBusy, kDeviceIndex };

void raise(int which, const char* what, void (*extra)(nb::object&, const void*) = nullptr, const void* e = nullptr) {
  nb::object exc = nb::borrow(g_cls[which])(nb::str(what));
  if (extra) extra(exc, e);
  PyErr_SetObject(g_cls[which], exc.ptr());
}

}  // namespace

void bind_errors(nb::module_& m) {
  nb::module_ errs = nb::module_::import_("dvanet._errors");
  const char* names[] = {"Error",    "InputError",       "WeightsError", "DeviceError", "ClError",
                         "BuildError", "DeviceLimitError", "OutputError",  "BusyError", "DeviceIndexError"};
  for (int i = 0; i <= kDeviceIndex; ++i) g_cls[i] = nb::object(errs.attr(names[i])).release().ptr();
  (void)m;
  nb::register_exception_translator([](const std::exception_ptr& p, void*) {
    try {
      std::rethrow_exception(p);
    } catch (const dvanet::ClError& e) {
      raise(kCl, e.what(), [](nb::object& x, const void* q) {
        const auto& c = *static_cast<const dvanet::ClError*>(q);
        x.attr("call") = c.call();
        x.attr("status") = c.status();
        x.attr("status_name") = dvanet::cl_status_name(c.status());
        x.attr("where") = c.where();
      }, &e);
    } catch (const dvanet::BuildError& e) {
      raise(kBuild, e.what(), [](nb::object& x, const void* q) {
        x.attr("log") = static_cast<const dvanet::BuildError*>(q)->log();
      }, &e);
    } catch (const dvanet::DeviceLimitError& e) {
      raise(kLimit, e.what());
    } catch (const dvanet::DeviceError& e) {
      raise(kDevice, e.what());
    } catch (const dvanet::WeightsError& e) {
      raise(kWeights, e.what());
    } catch (const dvanet::InputError& e) {
      raise(kInput, e.what());
    } catch (const dvanet::io::OutputError& e) {
      raise(kOutput, e.what());
    } catch (const dvanet::Error& e) {
      raise(kError, e.what());
    } catch (const DeviceIndexError& e) {
      raise(kDeviceIndex, e.what());
    } catch (const BusyError& e) {
      raise(kBusy, e.what());
    } catch (const cv::Exception& e) {
      raise(kError, ("OpenCV: " + e.msg).c_str());
    }
  });
}

}  // namespace dvpy
