// FLOPs and bytes of each kind of layer, from its shapes alone (docs/design.md, "Roofline"); the forward
// pass records one LayerCost per launch when profiling (src/model/network.cpp) and
// dvanet::roofline (include/dvanet/roofline.hpp) joins them with the kernel times.
#pragma once

#include "dvanet/dvanet.hpp"

namespace dvanet::net::cost {

// Conv2d k x k (dense, depthwise when groups == cin == cout, 1x1): {cin,ih,iw} -> {cout,oh,ow}, weights
// [cout][cin/groups][k][k] + bias; residual {cout,oh,ow} and SE scale {cin} read when present.
// Kind: "first convs" (dense k > 1), "MBConv depthwise", "MBConv pointwise" (k == 1).
LayerCost conv2d(int cin, int cout, int k, int groups, int ih, int iw, int oh, int ow, bool residual, bool scale);

// Conv3d k x k x k: {cin,D,H,W} -> {cout,oD,oH,oW}. wino_m > 0: the layer runs Winograd F(m^3, 3^3) with
// output channels padded to a multiple of wino_cob: its GEMM has ceil(oD/m) ceil(oH/m) ceil(oW/m)
// tiles x (m+2)^3 positions x cin x cout_padded multiply-adds and reads the transformed weights
// ((m+2)^3 x cin x cout_padded floats) instead of the direct ones. Kind: "Winograd 3x3x3",
// "32->1 heads" (cout == 1), "conv3d 1x1x1", "conv3d 3x3x3 stride 2", "conv3d 3x3x3 direct".
LayerCost conv3d(int cin, int cout, int k, int D, int H, int W, int oD, int oH, int oW, bool residual, int wino_m,
                 int wino_cob);

// ConvTranspose3d k3 s2: {cin,D,H,W} -> {cout,2D,2H,2W}; every input voxel meets all 27 taps of every
// output channel. Kind "deconvolution".
LayerCost deconv3d(int cin, int cout, int D, int H, int W, bool residual);

// Windowed attention block on {c, tokens} (qkv c -> 3c, 64-token windows, final 1x1 c -> c). Kind "attention".
LayerCost attention(int c, double tokens);

// Squeeze-excitation of {c,H,W} with sq hidden units: the mean, fc1, fc2. Kind "MBConv SE".
LayerCost squeeze_excite(int c, int sq, int H, int W);

// Group-wise difference volume {groups,D,h,w} from two {c,h,w} feature maps times the channel
// attention {groups,h,w}. Kind "volume".
LayerCost diff_volume(int c, int groups, int D, int h, int w);

// C_tda = C_agg * softmax_d(att): {c,D,h,w} x {1,D,h,w}. Kind "softmax/regression".
LayerCost softmax_multiply(int c, int D, int h, int w);

// Disparity regression {1,D,h,w} -> {H,W}: trilinear upsampling to {maxdisp,H,W}, softmax, soft-argmin.
// Kind "softmax/regression".
LayerCost disparity_regression(int D, int h, int w, int maxdisp, int H, int W);

// Elementwise op on n values (reads n, writes n, flops_per_value each). Kind "other".
LayerCost elementwise(double n, double flops_per_value);

// Depth regression {c,h,w} -> {H,W}: bilinear upsampling, softmax over c, weighted sum. Kind "other".
LayerCost depth_regression(int c, int h, int w, int H, int W);

// Adds b into a (the same layer launched for both views); the kind stays a's (or b's when a has none).
void add(LayerCost& a, const LayerCost& b);

}  // namespace dvanet::net::cost
