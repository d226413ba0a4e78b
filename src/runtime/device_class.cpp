// The device-class defaults (device_class.hpp): one record per class, and the resolver.
#include "runtime/device_class.hpp"

#include "runtime/context.hpp"

namespace dvanet::rt {

namespace {

// CPUs (measured on PoCL and Intel's CPU runtime, AMD EPYC and Intel Xeon, 2 cores; bench/RESULTS.md):
// - conv3d 16 channels x 4 positions (8 ymm accumulators on AVX2's 16 registers), 5 at 3x3x3 stride 1
//   (the weights of a tap serve 5 positions; 6-12 % faster on both runtimes; at stride 2 slower);
//   narrower tiles only below 16 channels (the 1-channel classifiers); the rows mapping, whose
//   adjacent positions share input columns in registers, faster than the interleaved one on both.
// - deconv3d 8 x 8 (47-61 GFLOP per CPU-second against 41-57 with conv3d's 16 x 4).
// - Winograd: 128 work-items; the CPU layout 1.5x (F(2)) / 1.7x (F(4)) faster on PoCL, which runs a
//   work-item as a loop iteration; Intel's runtime maps work-items onto SIMD lanes as a GPU does, and
//   there the CPU layout is 1.4x slower at F(2), 1.2x faster at F(4).
// - Intel's runtime: the head kernel 2.4x faster than the rows mapping's 1x8 tile (on PoCL 2-3x
//   slower), depthwise 4 vectors per work-item (1.3-1.9x; PoCL within its drift with 4).
// - SE: 16 work-items per channel on contiguous float8 chunks (3-4x faster than 64 strided ones).
// - softmax_d / regression: 8 pixels as vector lanes (the softmax statistics once per pixel).
// - attention: no local memory (PoCL's barriers cost more than the reloads).
// - difference volume: 8 x positions per work-item as one vector on PoCL (about 10x faster than one
//   position per work-item; 16 no faster); Intel's runtime, which vectorizes across work-items, keeps
//   one position (3x faster there than the explicit vector).
// Fields in the order of device_class.hpp: name, layer table, fixed local; conv3d tiles, rows
// work-group, interleaved (lw, all blocks), head (lw, lc); deconv3d tiles; Winograd lws, cob, CPU
// layout F(2) F(4); conv2d VW/XV depthwise, pointwise, dense, channel variant; SE lanes, summation;
// softmax_d xv, cg; regression xv; attention local memory; volume vx.
constexpr ClassDefaults kCpu = {
    "cpu", true, true,
    {{16, 16, 4, 5}, {4, 4, 8, 8}, {1, 1, 8, 8}}, {8, 1, 1}, false, 8, false, false, 8, 1,
    {{8, 8, 8, 8}, {1, 4, 8, 8}},
    128, 16, true, true,
    8, 1, 8, 2, 8, 1, true,
    16, 2, 8, 32, 8, false, 8};

// Intel's CPU runtime: the CPU record but where it was measured otherwise (it maps neighbouring
// work-items onto SIMD lanes, as a GPU does): the head kernel, the channel-per-work-item Winograd
// layout at F(2), 4 vectors per work-item in depthwise layers, one position per work-item in the
// difference volume.
constexpr ClassDefaults intel_cpu_record(ClassDefaults c) {
  c.name = "intel-cpu";
  c.conv3d_head = true;
  c.wino_cpu_layout_f2 = false;
  c.dw_xv = 4;
  c.volume_vx = 1;
  return c;
}
constexpr ClassDefaults kIntelCpu = intel_cpu_record(kCpu);

// GPUs: 8 channels x 4 positions (the compilers keep it in registers: docs/gpu.md), the interleaved
// mapping (a warp's lanes on neighbouring x: coalesced) with 32 work-items along x and every channel
// block in the group, the head kernel 32 x 8; Winograd 64 work-items, channel blocks of 8, the
// channel-per-work-item layout; conv2d scalar lanes, 4 pixels per work-item; SE 64 strided lanes;
// one pixel (and one channel) per work-item in softmax_d and the streamed regression; the attention
// window in local memory.
constexpr ClassDefaults kGpu = {
    "gpu", false, false,
    {{8, 8, 4, 4}, {4, 4, 4, 4}, {1, 1, 8, 8}}, {0, 0, 0}, true, 32, true, true, 32, 8,
    {{0, 0, 0, 0}, {0, 0, 0, 0}},
    64, 8, false, false,
    1, 4, 1, 4, 1, 4, false,
    64, 0, 1, 1, 1, true, 1};

// Intel GPUs (a GPU that takes a required sub-group size, DeviceLimits::sub_group 16; the
// intel-arc-a770 profile): the GPU record with the register tiles that IGC compiles at SIMD16 for DG2
// (ocloc, tools/gpu/compile_matrix.py; at the GPU record's tiles it falls back to SIMD8, half the
// work-items per hardware thread): the direct conv3d 8 channels x 2 positions, deconv3d 4 x 4, the
// dense conv2d one pixel per work-item.
constexpr ClassDefaults intel_gpu_record(ClassDefaults c) {
  c.name = "intel-gpu";
  c.conv3d_tiles[0] = {8, 8, 2, 2};
  c.deconv3d_tiles[0] = {8, 4, 4, 4};
  c.deconv3d_tiles[1] = {1, 4, 4, 4};
  c.dense_xv = 1;
  return c;
}
constexpr ClassDefaults kIntelGpu = intel_gpu_record(kGpu);

}  // namespace

const ClassDefaults& class_defaults(const DeviceLimits& l) {
  if (!l.is_cpu) return l.sub_group == 16 ? kIntelGpu : kGpu;
  return l.intel_cpu ? kIntelCpu : kCpu;
}

}  // namespace dvanet::rt
