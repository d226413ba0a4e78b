// list_devices() and Model: numpy images in, numpy disparity / depth maps out, the GIL released
// while the library works.
//
// Thread policy: a dvanet::Model is not thread-safe. The wrapper keeps a `busy` flag; a second
// thread calling run() on the same Model while the first is inside raises dvanet.BusyError at once
// (nothing is queued, nothing is shared). Two Models in two threads run concurrently.
#include <atomic>
#include <chrono>
#include <functional>
#include <cstring>
#include <map>
#include <utility>

#include <nanobind/stl/map.h>
#include <nanobind/stl/pair.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include "bind.hpp"
#include "runtime/memory_size.hpp"
#include "runtime/settings.hpp"
#include "dvanet/dvanet.hpp"

namespace dvpy {
namespace {

using dvanet::InputError;

// ---- RunOptions from Python keyword arguments.
// To expose a new dvanet::RunOptions field, add one line here (its Python name and how to set it),
// its output to run_result() below when it has one, and the keyword to Model.run in
// python/dvanet/__init__.py and _dvanet.pyi. Unknown keywords are refused with the list of these.
using Setter = std::function<void(dvanet::RunOptions&, nb::handle)>;
const std::vector<std::pair<const char*, Setter>>& run_fields() {
  static const std::vector<std::pair<const char*, Setter>> f = {
      {"channel_attention", [](dvanet::RunOptions& o, nb::handle v) { o.channel_attention = nb::cast<bool>(v); }},
      {"probability", [](dvanet::RunOptions& o, nb::handle v) { o.probability = nb::cast<bool>(v); }},
      {"confidence", [](dvanet::RunOptions& o, nb::handle v) { o.confidence = nb::cast<bool>(v); }},
      {"min_confidence", [](dvanet::RunOptions& o, nb::handle v) { o.min_confidence = nb::cast<float>(v); }},
      {"lr_check", [](dvanet::RunOptions& o, nb::handle v) { o.lr_check = nb::cast<float>(v); }},
  };
  return f;
}

dvanet::RunOptions run_options(const nb::dict& kw) {
  dvanet::RunOptions o;
  for (auto [k, v] : kw) {
    const std::string key = nb::cast<std::string>(k);
    bool found = false;
    for (const auto& [name, set] : run_fields())
      if (key == name) {
        set(o, v);
        found = true;
      }
    if (!found) {
      std::string known;
      for (const auto& f : run_fields()) known += std::string(known.empty() ? "" : ", ") + f.first;
      throw InputError("Model.run: unknown option '" + key + "' (known: " + known + ")");
    }
  }
  return o;
}

// ---- numpy image -> ImageRGB8, by the rules of io::load_image_rgb8 (src/io/image.hpp): 16-bit
// samples become round(v / 257); gray is replicated; a 4th channel (alpha) is dropped. `bgr`: the
// channels are B, G, R[, A] (cv2.imread's order) instead of R, G, B[, A].
template <class T>
void convert(const AnyArray& a, int w, int h, int c, bool bgr, uint8_t* out) {
  const T* p = static_cast<const T*>(a.data());
  const int64_t sy = a.stride(0), sx = a.stride(1), sc = a.ndim() == 3 ? a.stride(2) : 0;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const T* px = p + y * sy + x * sx;
      uint8_t rgb[3];
      for (int k = 0; k < 3; ++k) {
        const int ch = c < 3 ? 0 : (bgr ? 2 - k : k);
        const unsigned v = unsigned(px[ch * sc]);
        rgb[k] = sizeof(T) == 1 ? uint8_t(v) : uint8_t((v + 128u) / 257u);
      }
      std::memcpy(out + (size_t(y) * w + x) * 3, rgb, 3);
    }
}

dvanet::ImageRGB8 to_rgb8(const AnyArray& a, const char* which, bool bgr) {
  const std::string name = std::string(which) + " image";
  const bool u8 = a.dtype() == nb::dtype<uint8_t>(), u16 = a.dtype() == nb::dtype<uint16_t>();
  if (!u8 && !u16)
    throw InputError(name + ": unsupported dtype (" + std::to_string(int(a.dtype().code)) + ":" +
                     std::to_string(a.dtype().bits) + " bits); uint8 or uint16 arrays are accepted");
  if (a.ndim() != 2 && a.ndim() != 3)
    throw InputError(name + ": " + std::to_string(a.ndim()) + "-D array; HxW, HxWx1, HxWx3 or HxWx4 expected");
  const int c = a.ndim() == 3 ? int(a.shape(2)) : 1;
  if (c != 1 && c != 3 && c != 4)
    throw InputError(name + ": " + std::to_string(c) + " channels; 1 (gray), 3 (RGB, or BGR with bgr=True) or 4 "
                     "(RGBA / BGRA) expected");
  if (a.shape(0) > 16384 || a.shape(1) > 16384)
    throw InputError(name + " is " + std::to_string(a.shape(1)) + "x" + std::to_string(a.shape(0)) +
                     ", above the limit of 16384 pixels a side");
  dvanet::ImageRGB8 im;
  im.width = int(a.shape(1));
  im.height = int(a.shape(0));
  im.data.resize(size_t(im.width) * im.height * 3);
  if (u8) convert<uint8_t>(a, im.width, im.height, c, bgr, im.data.data());
  else convert<uint16_t>(a, im.width, im.height, c, bgr, im.data.data());
  return im;
}

double monotonic_s() {  // the clock of Python's time.monotonic() (CLOCK_MONOTONIC on Linux)
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

struct PyModel {
  std::unique_ptr<dvanet::Model> model;
  std::atomic<bool> busy{false};
};

struct BusyGuard {
  std::atomic<bool>& flag;
  explicit BusyGuard(std::atomic<bool>& f) : flag(f) {
    if (flag.exchange(true))
      throw BusyError("Model.run: this Model is already running in another thread; a Model is not "
                      "thread-safe: use one Model per thread");
  }
  ~BusyGuard() { flag.store(false); }
};

nb::dict run_result(dvanet::Outputs&& o, double t0, double t1) {
  nb::dict r;
  const size_t h = size_t(o.height), w = size_t(o.width);
  r["width"] = o.width;
  r["height"] = o.height;
  r["disparity"] = to_numpy(std::move(o.disparity), {h, w});
  r["depth_norm"] = to_numpy(std::move(o.depth_norm), {h, w});
  if (!o.channel_attention.empty())
    r["channel_attention"] = to_numpy(std::move(o.channel_attention), {32, size_t(o.att_height), size_t(o.att_width)});
  if (!o.probability.empty()) {
    const size_t d = o.probability.size() / (h * w);
    r["probability"] = to_numpy(std::move(o.probability), {d, h, w});
  }
  if (!o.confidence.empty()) r["confidence"] = to_numpy(std::move(o.confidence), {h, w});
  if (!o.valid.empty()) {
    std::vector<float> v(o.valid.begin(), o.valid.end());  // 1 = valid, 0 = invalid
    r["valid"] = to_numpy(std::move(v), {h, w});
  }
  if (!o.disparity_right.empty()) r["disparity_right"] = to_numpy(std::move(o.disparity_right), {h, w});
  r["stage_ms"] = o.stage_ms;
  r["layer_ms"] = o.layer_ms;
  r["total_ms"] = o.total_ms;
  r["started"] = t0;
  r["finished"] = t1;
  return r;
}

}  // namespace

void bind_model(nb::module_& m) {
  nb::class_<dvanet::DeviceInfo>(m, "DeviceInfo")
      .def_ro("index", &dvanet::DeviceInfo::index)
      .def_ro("platform", &dvanet::DeviceInfo::platform)
      .def_ro("name", &dvanet::DeviceInfo::name)
      .def_ro("vendor", &dvanet::DeviceInfo::vendor)
      .def_ro("type", &dvanet::DeviceInfo::type)
      .def_ro("version", &dvanet::DeviceInfo::version)
      .def_ro("driver", &dvanet::DeviceInfo::driver)
      .def_ro("global_mem", &dvanet::DeviceInfo::global_mem)
      .def_ro("max_alloc", &dvanet::DeviceInfo::max_alloc)
      .def_ro("compute_units", &dvanet::DeviceInfo::compute_units)
      .def("__repr__", [](const dvanet::DeviceInfo& d) {
        return "DeviceInfo(index=" + std::to_string(d.index) + ", platform='" + d.platform + "', name='" + d.name +
               "', type='" + d.type + "', global_mem=" + std::to_string(d.global_mem) + ")";
      });

  // dvanet::self_test() as a dict: device, weights, fixture, width, height, maxdisp, default_pass
  // and paths (a list of dicts with the fields of SelfTestPath).
  m.def(
      "self_test",
      [](int device, const std::string& weights, const std::string& fixture) {
        dvanet::SelfTestOptions so;
        so.device = device;
        so.weights = weights;
        so.fixture = fixture;
        dvanet::SelfTestReport rep;
        {
          nb::gil_scoped_release nogil;
          rep = dvanet::self_test(so);
        }
        nb::dict r;
        r["device"] = rep.device;
        r["weights"] = rep.weights;
        r["fixture"] = rep.fixture;
        r["width"] = rep.width;
        r["height"] = rep.height;
        r["maxdisp"] = rep.maxdisp;
        r["default_pass"] = rep.default_pass;
        nb::list paths;
        for (const auto& p : rep.paths) {
          nb::dict d;
          d["name"] = p.name;
          d["is_default"] = p.is_default;
          d["ran"] = p.ran;
          d["pass"] = p.pass;
          d["mean_abs"] = p.mean_abs;
          d["max_abs"] = p.max_abs;
          d["mean_bar"] = p.mean_bar;
          d["max_bar"] = p.max_bar;
          d["seconds"] = p.seconds;
          d["note"] = p.note;
          paths.append(d);
        }
        r["paths"] = paths;
        return r;
      },
      nb::arg("device"), nb::arg("weights"), nb::arg("fixture"));

  m.def("list_devices", [] {
    nb::gil_scoped_release nogil;
    return dvanet::list_devices();
  });

  m.def("list_device_profiles", [] { return dvanet::list_device_profiles(); });

  // dvanet::Model::plan as a dict (python/dvanet/__init__.py, plan()).
  m.def(
      "plan",
      [](const std::string& weights, int device, int maxdisp, double scale, const std::string& precision,
         const std::string& max_memory, int width, int height, const nb::dict& kw, const std::string& profile,
         const std::string& dump_programs) {
        dvanet::ModelOptions o;
        o.precision = dvanet::rt::parse_precision(precision, "precision");
        o.weights = weights;
        o.device = device;
        o.maxdisp = maxdisp;
        o.scale = scale;
        if (!max_memory.empty()) o.max_device_memory = dvanet::rt::parse_memory_size(max_memory, "max_memory");
        const dvanet::RunOptions ro = run_options(kw);
        dvanet::RunPlan p;
        {
          nb::gil_scoped_release nogil;
          p = dvanet::Model::plan(o, width, height, ro, {profile, dump_programs});
        }
        nb::dict r;
        r["device"] = p.device.name;
        r["platform"] = p.device.platform;
        r["profile"] = p.profile;
        r["device_class"] = p.device_class;
        r["width"] = p.width;
        r["height"] = p.height;
        r["maxdisp"] = p.maxdisp;
        r["device_bytes"] = p.device_bytes;
        nb::dict t;
        t["tiles_x"] = p.tiles.tiles_x;
        t["tiles_y"] = p.tiles.tiles_y;
        t["tile_width"] = p.tiles.tile_width;
        t["tile_height"] = p.tiles.tile_height;
        r["tiles"] = t;
        nb::list launches;
        for (const auto& l : p.launches) {
          nb::dict d;
          d["layer"] = l.layer;
          d["program"] = l.program;
          d["kernel"] = l.kernel;
          d["options"] = l.options;
          d["where"] = l.where;
          d["global"] = l.global;
          d["local"] = l.local;
          launches.append(d);
        }
        r["launches"] = launches;
        nb::dict costs;
        for (const auto& [name, c] : p.layer_cost) {
          nb::dict d;
          d["kind"] = c.kind;
          d["flops"] = c.flops;
          d["gemm_flops"] = c.gemm_flops;
          d["bytes_read"] = c.bytes_read;
          d["bytes_written"] = c.bytes_written;
          costs[nb::str(name.c_str())] = d;
        }
        r["layer_cost"] = costs;
        return r;
      },
      nb::arg("weights"), nb::arg("device"), nb::arg("maxdisp"), nb::arg("scale"), nb::arg("precision"),
      nb::arg("max_memory"), nb::arg("width"), nb::arg("height"), nb::arg("options"), nb::arg("profile"),
      nb::arg("dump_programs"));

  nb::class_<PyModel>(m, "Model")
      .def("__init__",
           [](PyModel* self, const std::string& weights, int device, int maxdisp, const std::string& cache_dir,
              const std::string& tuning_file, bool profiling, double scale, const std::string& precision,
              const std::string& max_memory) {
             dvanet::ModelOptions o;
             o.precision = dvanet::rt::parse_precision(precision, "precision");  // InputError: fp32 or fp16
             o.weights = weights;
             o.device = device;
             o.maxdisp = maxdisp;
             o.cache_dir = cache_dir;
             o.tuning_file = tuning_file;
             o.profiling = profiling;
             o.scale = scale;
             // "" = no budget; else bytes or a size with a unit (runtime/memory_size.hpp), InputError naming it
             if (!max_memory.empty()) o.max_device_memory = dvanet::rt::parse_memory_size(max_memory, "max_memory");
             std::unique_ptr<dvanet::Model> model;
             {
               nb::gil_scoped_release nogil;  // loading and compiling take a while
               // The library reports a device index out of range as an InputError (dvanet_cl exits
               // with 2); Python raises it as DeviceIndexError, both an InputError and a DeviceError.
               const bool out_of_range = device < 0 || size_t(device) >= dvanet::list_devices().size();
               try {
                 model = std::make_unique<dvanet::Model>(o);
               } catch (const dvanet::InputError& e) {
                 if (out_of_range) throw DeviceIndexError(e.what());
                 throw;
               }
             }
             new (self) PyModel();
             self->model = std::move(model);
           },
           nb::arg("weights"), nb::arg("device"), nb::arg("maxdisp"), nb::arg("cache_dir"), nb::arg("tuning_file"),
           nb::arg("profiling"), nb::arg("scale") = 1.0, nb::arg("precision") = "fp32", nb::arg("max_memory") = "")
      .def("run",
           [](PyModel& self, const AnyArray& left, const AnyArray& right, bool bgr, const nb::dict& kw) {
             const dvanet::RunOptions ro = run_options(kw);
             BusyGuard guard(self.busy);
             dvanet::Outputs out;
             double t0, t1;
             {
               nb::gil_scoped_release nogil;
               const dvanet::ImageRGB8 l = to_rgb8(left, "left", bgr), r = to_rgb8(right, "right", bgr);
               t0 = monotonic_s();
               out = self.model->run(l, r, ro);
               t1 = monotonic_s();
             }
             return run_result(std::move(out), t0, t1);
           },
           nb::arg("left"), nb::arg("right"), nb::arg("bgr"), nb::arg("options"))
      .def_prop_ro("maxdisp", [](const PyModel& s) { return s.model->maxdisp(); })
      .def_prop_ro("scale", [](const PyModel& s) { return s.model->scale(); })
      .def_prop_ro("metadata", [](const PyModel& s) { return s.model->metadata(); })
      .def_prop_ro("device", [](const PyModel& s) { return s.model->device(); })
      .def_prop_ro("peak_device_bytes", [](const PyModel& s) { return s.model->peak_device_bytes(); })
      .def("memory_needed", [](const PyModel& s, int w, int h) { return s.model->memory_needed(w, h); })
      .def("tile_plan",
           [](const PyModel& s, int w, int h, bool probability) {
             dvanet::RunOptions ro;
             ro.probability = probability;
             const dvanet::TilePlan t = s.model->tile_plan(w, h, ro);
             nb::dict d;
             d["tiles_x"] = t.tiles_x;
             d["tiles_y"] = t.tiles_y;
             d["tile_width"] = t.tile_width;
             d["tile_height"] = t.tile_height;
             d["net_width"] = t.net_width;
             d["net_height"] = t.net_height;
             d["context"] = t.context;
             d["budget"] = t.budget;
             d["tile_bytes"] = t.tile_bytes;
             d["untiled_bytes"] = t.untiled_bytes;
             d["tiled"] = t.tiled();
             return d;
           },
           nb::arg("width"), nb::arg("height"), nb::arg("probability") = false);
}

}  // namespace dvpy
