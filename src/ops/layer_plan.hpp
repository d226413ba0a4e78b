// The plan of one convolution layer: which kernel runs it, with which tile, work-group, local
// memory and weight layout. Resolved once, when the layer's weights are uploaded (conv3d_weights,
// deconv3d_weights, attention_weights by the functions of src/ops/conv3d_plan.cpp; conv2d_weights by
// plan_conv2d in src/ops/conv2d.cpp), from the
// context's settings, its tuning file (global knobs and per-layer table), the built-in per-layer
// table and the device-class defaults (runtime/device_class.hpp), in that order of precedence;
// stored with the weights (ConvWeights::plan, ::plan2d) and executed by the launchers, which decide nothing
// of their own. Weight packing depends only on the plan. What only the compiled kernel or the
// input's shape can tell stays at the launch: a work-group narrowed to what the compiled kernel
// allows (kernel_work_group, e.g. by its registers), the rows mapping's work-group per output
// extent on GPUs, and the global sizes. A context whose settings change after the upload keeps the
// plan the weights were uploaded with (upload again to plan again).
#pragma once
#include <string>

namespace dvanet::ops {

// The direct kernels of cl/conv3d_rows.cl (Rows, Linear), cl/conv3d_interleaved.cl and
// cl/conv3d_head.cl (Cout == 1).
enum class DirectMap { Rows, Linear, Interleaved, Head };

struct DirectPlan {
  DirectMap map = DirectMap::Rows;
  int cob = 8;  // output channels per work-item (one vector; the weights are packed by it)
  int xb = 4;   // output x positions per work-item
  // Work-group {lw, lc}: Interleaved and Head always set (lw along x, lc channel blocks / input
  // channel slices); Rows and Linear: the settings' or the per-layer table's, 0 = the launch's
  // choice (rows: the class's fixed shape or one fitted to the output; linear: the kernel's
  // preferred multiple).
  int lw = 0, lc = 0;
  int cic = 0;  // Interleaved: input channels staged in local memory per barrier pair (0: no staging)
};

// Winograd F(m^3, 3^3) of a 3x3x3 stride-1 layer (cl/conv3d_winograd.cl).
struct WinoPlan {
  int m = 0;            // 2 or 4; 0: the layer has no Winograd weights
  int cob = 0;          // channel block of U = G g G^T, [(m+2)^3][cout/cob][cin][cob]
  int lws = 0;          // work-group (the tuning file's, else the class's, within the device)
  bool chunked = false; // conv3d_wino_chunked (F(2)): the whole block does not fit, or the table says so
  int cc = 0, kc = 0;   // chunked: input / output channels per chunk
  bool cpu_layout = false;  // the whole-block kernel's channel-lane transforms (-DCH_OUT=1 -DIN4=1)
};

enum class Conv3dRoute { Direct, Winograd, CLBlast };

struct Conv3dPlan {
  // The route of a call. CLBlast: a call whose residual is its output runs the direct kernel (the
  // GEMM would overwrite the residual before the epilogue reads it); Winograd: a kernel the driver
  // compiles narrower than 16 work-items runs the direct kernel.
  Conv3dRoute route = Conv3dRoute::Direct;
  DirectPlan direct;      // the Direct route, and the fallback of the other two
  WinoPlan wino;          // the Winograd route's (m 0 on the other routes)
  bool gemm_copy = false; // the weights hold the plain [cout][cin*k^3] copy after the packed layout
  std::string key;        // the layer's key in the per-layer table (rt::layer_key)
};

// A 2D convolution (cl/conv2d_dense.cl, cl/conv2d_pointwise.cl, cl/conv2d_depthwise.cl, or im2col +
// CLBlast SGEMM: cl/im2col2d.cl).
enum class Conv2dKernel { Dense, Pointwise, Depthwise, CLBlast };

struct Conv2dPlan {
  Conv2dKernel kernel = Conv2dKernel::Dense;
  int vw = 1, xv = 1;  // direct kernels: pixels per vector (VW), vectors per work-item (XV)
  bool chv = false;    // Dense: the channel-vector variant (-DCHV=1, its own pixel tile)
  int cout_tile = 8;   // Dense / Pointwise (and CLBlast's packed part): output channels per block
  bool gemm_copy = false;  // the weights hold the plain [cout][cin*k*k] copy after the packed layout
};

}  // namespace dvanet::ops
