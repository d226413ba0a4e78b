#!/usr/bin/env python3
"""Mutation check of the test suite: plant small semantic defects, one at a time, in a scratch copy
of the repository and run the tests that should catch each; every mutant must be killed.

usage: python3 tools/mutants/run_mutants.py [--scratch DIR] [--only ID[,ID...] | --quick] [--list] [--keep]

* The scratch copy is DIR/src (default /tmp/dvanet-mutants): the tracked files of the working tree
  (`git ls-files`, so uncommitted edits are included), configured and built once in DIR/build
  (Release, as the README builds), with its own kernel cache DIR/cache. The real tree is never
  written to.
* Each mutant is (id, file, old text, new text, tests, description): `old` must occur exactly once
  in the file (else the mutant is STALE: the code moved and the list needs updating, reported and
  counted as a failure of the check). The file is patched, the tests' targets are rebuilt and the
  tests run; a failing test (or a failing build of the tests) KILLS the mutant, a green run means it
  SURVIVED. The file is restored before the next one. `tests` is one of
    - a ctest regex: `ctest -R regex`;
    - DT(target, ncases, filter): the doctest binary `target` on its own, `--test-case=filter`,
      through tests/run_doctest.sh (exactly `ncases` cases must run and pass, so a renamed case
      cannot make the filter match nothing), with the unit tests' environment (DVANET_TUNING=off);
      for a costly binary of which a few cases are the ones that notice;
    - PY(pytest args): the Python package (python/src) built from the scratch copy and installed
      into a venv, DIR/venv (made once: scikit-build-core, nanobind, numpy, pytest from PyPI; the
      build folder DIR/build-py is kept, so a mutant rebuilds one file), then `pytest ARGS` from
      the scratch copy's tests/python.
* --quick: the QUICK subset (about 10 minutes of mutants on 2 cores: one or two per area, kernels,
  host code, the apps' exit codes, data, the plan), which .ci/run runs on every change. With
  --only or --quick the scratch build builds only the targets those mutants' tests need.
* --seed-cache DIR: the scratch program cache starts as a copy of DIR's entries (CI: stage 1's).
* ccache is used for the scratch builds when it is installed (CCACHE_BASEDIR = the scratch folder).
* Kinds besides source edits: data mutants (a float64 .npy fixture shifted, bytes of the bundled
  model flipped) and the oclgrind pass-through (oclgrind replaced by a script that runs the test
  binary on the normal driver, by reconfiguring DVANET_OCLGRIND for that one mutant).
* Output: one line per mutant and a summary `N killed, M survived, S stale or timed out`; exit 0
  only when every mutant was killed. A mutant whose tests failed only by ctest's timeout is TIMEOUT,
  not killed (the tests did not show the defect; e.g. a cold PoCL recompiling every program on a
  loaded machine): rerun it. A JSON report is written to DIR/report.json.

A full run takes about two and a half hours on the shared 2-core machine (2026-12-25, loaded: 36 of
the first 42 mutants in 86 minutes; the 30 added in issue 35's second pass, dvanet_eval, dvanet_tune,
video and Python options, 13-59 s each, about 12 minutes): the test_network and test_cli mutants, the kernel mutants of cl/common.cl
(PoCL then recompiles every program) and the oclgrind baseline (every oclgrind test) dominate; each
other mutant rebuilds one file and relinks its tests. Results of the last full run: docs/testing.md.
"""
import argparse
import json
import os
import re
import shlex
import shutil
import struct
import subprocess
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

NET = "^test_network$"


def DT(target, ncases, filt):
    """A doctest binary's cases (see the docstring)."""
    return ("doctest", target, ncases, filt)


def PY(args):
    """pytest over the installed Python package (see the docstring)."""
    return ("pytest", args)


# dvanet_eval's cases of test_eval_datasets (the tool run as a process on tiny files; ~10 s)
EVAL = DT("test_eval_datasets", 9, "dvanet_eval*")
# dvanet_tune's options (the tool run as a process on --quick shapes; ~15 s)
TUNE = DT("test_tuning", 1, "dvanet_tune --dry-run*")


def same_file(rel, tests, rows):
    """Mutants of one file with the same tests, from rows of (id, old, new, what)."""
    return [(mid, rel, old, new, tests, what) for mid, old, new, what in rows]


def describe_tests(t):
    if isinstance(t, str):
        return t
    if t[0] == "doctest":
        return f"{t[1]} --test-case='{t[3]}' ({t[2]} cases)"
    return f"pytest {t[1]}"


TIMED_OUT = -1000  # run_tests: the tests failed only by ctest's timeout (not a kill: the defect was not seen)

# (id, file, old, new, tests, what the defect is)
MUTANTS = [
    ("pad_off_by_one", "src/model/model.cpp",
     "const int top = Hp - im.height;", "const int top = Hp - im.height - (Hp > im.height ? 1 : 0);",
     NET, "top padding one row short (image shifted up by one row inside the padded plane)"),
    ("bgr_for_rgb", "src/model/model.cpp",
     "* im.width + x) * 3 + c]) / 255.0f;", "* im.width + x) * 3 + (2 - c)]) / 255.0f;",
     NET + "|^test_cli$", "images fed as BGR instead of RGB"),
    ("mask_quirk_inverted", "src/ops/attention.cpp",
     "const int mask_on = (pad_b > 0 && pad_r > 0) ? 1 : 0;",
     "const int mask_on = (pad_b > 0 || pad_r > 0) ? 1 : 0;",
     NET + "|^test_attention$", "attention mask applied when only one side is padded"),
    ("regression_bias_1e-3", "cl/regression.cl",
     "RSTORE(wsum / sum, 0, r);", "RSTORE(wsum / sum + 1e-3f, 0, r);",
     NET, "+1e-3 px bias in the soft-argmin"),
    ("leaky_slope", "cl/common.cl",
     "return select((v) * 0.01f, (v), (v) >= (T)(0.0f));", "return select((v) * 0.02f, (v), (v) >= (T)(0.0f));",
     NET + "|^test_conv3d$", "LeakyReLU slope 0.02 instead of 0.01"),
    ("deconv_tap_parity", "cl/deconv3d.cl",
     "  *i0 = o >> 1;", "  *i0 = (o + 1) >> 1;",
     "^test_deconv3d$|" + NET, "wrong tap/stride arithmetic in the transposed convolution (z and y axes)"),
    ("mbconv_residual_dropped", "src/model/network.cpp",
     "m.residual ? &in : nullptr", "nullptr",
     NET, "the MBConv residual connection dropped"),
    ("default_maxdisp", "include/dvanet/weights.hpp",
     "constexpr int kPaperMaxdisp = 192;", "constexpr int kPaperMaxdisp = 128;",
     "^test_cli$|^test_convert$", "the default maxdisp of original checkpoints 128 instead of 192"),
    ("metadata_maxdisp_ignored", "src/model/model.cpp",
     "const int maxdisp = o.maxdisp != 0 ? o.maxdisp : model_maxdisp(meta, o.weights);",
     "const int maxdisp = o.maxdisp != 0 ? o.maxdisp : kPaperMaxdisp;",
     "^test_cli$|^test_convert$", "a model's own maxdisp (metadata) ignored"),
    ("safetensors_truncation_accepted", "src/weights/safetensors.cpp",
     "    if (it.end > data_size)\n", "    if (it.end > data_size + 4096)\n",
     "^test_weights$", "a tensor running past the end of the file accepted"),
    ("bn_eps", "src/ops/batchnorm.cpp",
     "const double v = double(var[c]) + 1e-5;", "const double v = double(var[c]) + 1e-3;",
     NET, "BatchNorm eps 1e-3 instead of 1e-5"),
    ("pfm_row_order", "src/io/pfm.cpp",
     "for (int y = height - 1; y >= 0; --y) {  // bottom row first",
     "for (int y = 0; y < height; ++y) {  // bottom row first",
     "^test_io$|^test_cli$", "PFM rows written top to bottom"),
    ("png16_scale", "src/io/outputs.cpp",
     "const double v = std::round(double(d) * 256.0);", "const double v = std::round(double(d) * 255.0);",
     "^test_io$|^test_cli$", "16-bit PNG scaled by 255 instead of 256"),
    ("depth_weights_31", "cl/upsample2d.cl",
     "num / (den * (float)(C - 1))", "num / (den * (float)C)",
     NET + "|^test_upsample2d$", "depth regression weights c/32 instead of c/31"),
    ("diff_volume_shift", "cl/diff_volume.cl",
     "if (x < d) return 0.0f;\n  __global const float* rd = r - d;",
     "if (x < d + 1) return 0.0f;\n  __global const float* rd = r - d - 1;",
     NET + "|^test_diff_volume$", "difference volume shifted by one disparity"),
    # confidence, validity, scale (docs/design.md "Confidence", "Validity", "Scale")
    ("confidence_window_1px", "cl/regression.cl",
     "(int)ceil(dh - 2.0f)), hi = min(maxdisp - 1, (int)floor(dh + 2.0f));",
     "(int)ceil(dh - 1.0f)), hi = min(maxdisp - 1, (int)floor(dh + 1.0f));",
     "^test_regression$|^test_stereo$", "confidence summed over +-1 px instead of +-2 px"),
    ("lr_check_wrong_side", "src/model/stereo_post.cpp",
     "std::lround(double(x) - double(d));", "std::lround(double(x) + double(d));",
     "^test_stereo$|^test_cli_stereo$", "the left-right check reads the right view at x + d"),
    ("scale_not_divided", "src/model/model.cpp",
     "const float to_full = float(W) / float(Ws);", "const float to_full = 1.0f;",
     "^test_stereo$|^test_cli_stereo$", "scaled disparities returned in network pixels"),
    ("invalid_not_marked", "src/model/stereo_post.cpp",
     "if (!valid[i]) disp[i] = std::numeric_limits<float>::infinity();", "(void)valid[i];",
     "^test_stereo$|^test_cli_stereo$", "invalid pixels keep their disparity"),
    # the apps' exit codes (apps/dvanet_cl.cpp's header: 2 usage and input, 3 device and runtime)
    ("exit_input_error_3", "apps/dvanet_cl.cpp",
     "    std::fprintf(stderr, \"dvanet_cl: %s\\n\", one_line(e.what()).c_str());\n    return 2;\n  } catch (const BuildError& e) {",
     "    std::fprintf(stderr, \"dvanet_cl: %s\\n\", one_line(e.what()).c_str());\n    return 3;\n  } catch (const BuildError& e) {",
     DT("test_cli", 1, "dvanet_cl: input errors exit 2 naming the file"), "dvanet_cl: an input error exits 3 instead of 2"),
    ("exit_device_error_2", "apps/dvanet_cl.cpp",
     "  } catch (const DeviceError& e) {\n    std::fprintf(stderr, \"dvanet_cl: %s\\n\", one_line(e.what()).c_str());\n    return 3;",
     "  } catch (const DeviceError& e) {\n    std::fprintf(stderr, \"dvanet_cl: %s\\n\", one_line(e.what()).c_str());\n    return 2;",
     DT("test_cli", 1, "dvanet_cl: device and runtime errors exit 3*"), "dvanet_cl: a device error exits 2 instead of 3"),
    ("folder_failure_exit_0", "apps/dvanet_cl/dirs.cpp",
     "  return failed ? 3 : 0;", "  return 0;",
     DT("test_folder_runs", 1, "folder run: a failing pair*"), "a folder run with a failed pair exits 0"),
    # --skip-existing: the outputs a run would write (apps/dvanet_cl/pair.cpp output_names)
    ("skip_list_no_confidence", "apps/dvanet_cl/pair.cpp",
     "  for (auto& n : stereo_output_names(o.args, stem)) v.push_back(n);\n", "",
     DT("test_folder_runs", 1, "folder run --skip-existing with the options that add outputs*"),
     "--skip-existing's list without --confidence's files (a pair missing them is skipped)"),
    ("skip_list_no_ply", "apps/dvanet_cl/pair.cpp",
     "  if (o.metric.on && o.args.ply) v.push_back(stem + \".ply\");\n", "",
     DT("test_folder_runs", 1, "folder run --skip-existing with the options that add outputs*"),
     "--skip-existing's list without the --ply point cloud"),
    ("skip_list_no_depth", "apps/dvanet_cl/pair.cpp",
     "  if (o.metric.on) v.push_back(stem + \"_depth.pfm\");\n", "",
     DT("test_folder_runs", 1, "folder run --skip-existing with the options that add outputs*"),
     "--skip-existing's list without the calibration's metric depth"),
    ("skip_list_no_rectified", "apps/dvanet_cl/pair.cpp",
     "  if (o.rectify) v.insert(v.end(), {stem + \"_rect_left.png\", stem + \"_rect_right.png\"});\n", "",
     DT("test_folder_runs", 1, "folder run --skip-existing with the options that add outputs*"),
     "--skip-existing's list without --rectify's views"),
    # folder runs: a live process's temporaries are kept (apps/dvanet_cl/dirs.cpp)
    ("temporaries_liveness_dropped", "apps/dvanet_cl/dirs.cpp",
     "pid == long(::getpid()) || (::kill(pid_t(pid), 0) == 0 || errno != ESRCH)) continue;",
     "pid == long(::getpid())) continue;",
     DT("test_folder_runs", 1, "folder run: a live process's temporaries are kept*"),
     "a folder run removes the temporaries of a process that is still running"),
    # rectification (src/io/rectify.cpp)
    ("rectify_right_with_left_maps", "src/io/rectify.cpp",
     "one(right, \"right\", m.map2x, m.map2y, right_out);", "one(right, \"right\", m.map1x, m.map1y, right_out);",
     "^test_rectify$", "the right view remapped with the left camera's rectification maps"),
    # WRDE (src/eval/metrics.cpp)
    ("wrde_relative_to_estimate", "src/eval/metrics.cpp",
     "s[k - 1] += std::fabs(ze - zg) / zg;", "s[k - 1] += std::fabs(ze - zg) / ze;",
     "^test_metrics$", "WRDE's relative depth error divided by the estimate's depth, not the ground truth's"),
    ("wrde_min_pixels_inclusive", "src/eval/metrics.cpp",
     "if (cnt[b] > c.min_pixels) {", "if (cnt[b] >= c.min_pixels) {",
     "^test_metrics$", "a WRDE bin counted with exactly min_pixels pixels (the rule is more than)"),
    # the pickle allow-list (src/weights/pickle_reader.cpp)
    ("pickle_allow_list_prefix", "src/weights/pickle_reader.cpp",
     "} else if (full == \"torch._utils._rebuild_tensor_v2\") {",
     "} else if (module.rfind(\"torch\", 0) == 0 && name.rfind(\"_\", 0) == 0) {",
     "^test_weights$", "the allow-list matched by prefix: any torch*._* global taken for _rebuild_tensor_v2"),
    # half (fp16) stores in the kernels (cl/common.cl)
    ("half_store_rtz", "cl/common.cl",
     "#define DV_ST(p, i, v) vstore_half_rte((v), (i), (p))", "#define DV_ST(p, i, v) vstore_half_rtz((v), (i), (p))",
     "^test_precision$", "fp16 element stores round toward zero instead of to nearest even"),
    ("half_store_unaligned_lane", "cl/common.cl",
     "  vstore_half_rte(v.s3, 3, p);", "  vstore_half_rte(v.s2, 3, p);",
     "^test_precision$", "the unaligned 4-wide half store writes lane 2 into element 3"),
    ("half_store_rtz_diff_volume", "cl/diff_volume.cl",
     "      for (int i = 0; i < VX && x0 + i < w; ++i) DV_ST(o, d * plane + i, dv_value(l + i, r + i, a + i, CPG, plane, x0 + i, d));",
     "      for (int i = 0; i < VX && x0 + i < w; ++i) {\n#if DV_HALF\n        vstore_half_rtz(dv_value(l + i, r + i, a + i, CPG, plane, x0 + i, d), d * plane + i, o);\n#else\n        DV_ST(o, d * plane + i, dv_value(l + i, r + i, a + i, CPG, plane, x0 + i, d));\n#endif\n      }",
     DT("test_precision", 1, "fp16 difference volume*"),
     "the fp16 difference volume's per-position stores (a vector cut by the row's end) rounding toward zero (within kRtol: caught by the half-ulp check)"),
    # the program-binary cache's verification (src/runtime/program_cache.cpp)
    ("cache_checksum_ignored", "src/runtime/program_cache.cpp",
     "return sum == fnv1a(std::string(bin.begin(), bin.end()));", "return sum == sum;",
     "^test_runtime$|^test_cache_concurrency$", "a cached binary whose checksum does not match is used"),
    # the plan (Model::plan: a planned launch that differs from what runs)
    ("plan_work_group", "src/runtime/context.cpp",
     "  if (v < limits_.max_work_group) kernels_narrowed_ = true;\n  return v;\n}",
     "  if (v < limits_.max_work_group) kernels_narrowed_ = true;\n  return planned_handle(k) ? std::min<size_t>(v, 128) : v;\n}",
     DT("test_network", 1, "end-to-end cases*"),
     "the plan assumes a kernel work-group of at most 128 (a run gets the device's: the SE layers' local size differs)"),
    # The layer plans (src/ops/layer_plan.hpp): resolved at upload, executed as stored
    ("plan_resolved_at_launch", "src/ops/conv3d.cpp",
     "  const Conv3dPlan& p = w.plan;\n",
     "  const Conv3dPlan p = detail3d::plan_conv3d(ctx, w.cin, w.cout, w.k, w.stride);\n",
     DT("test_conv3d", 1, "conv3d CLBlast path: PyTorch fixture*"),
     "conv3d plans again at every launch from the context's settings instead of running the plan its weights were packed for"),
    ("plan2d_resolved_at_launch", "src/ops/conv2d.cpp",
     "  const Conv2dPlan& p = w.plan2d;\n",
     "  const Conv2dPlan p = plan_conv2d(ctx, w.cin, w.cout, w.k, w.stride, w.groups);\n",
     DT("test_conv2d", 1, "conv2d plan*"),
     "conv2d plans again at every launch instead of running the plan its weights were packed for"),
    # Python argument conversion (python/src/model.cpp; the installed package under pytest)
    ("py_uint16_truncated", "python/src/model.cpp",
     "uint8_t((v + 128u) / 257u)", "uint8_t(v / 257u)",
     PY("tests/python/test_model.py::test_gray_layouts"), "Python: 16-bit samples truncated instead of rounded"),
    ("py_bgr_ignored", "python/src/model.cpp",
     "const int ch = c < 3 ? 0 : (bgr ? 2 - k : k);", "const int ch = c < 3 ? 0 : k;",
     PY("tests/python/test_model.py::test_input_conventions_give_identical_outputs"), "Python: bgr=True ignored"),
    # dvanet_eval's options and exit codes (apps/dvanet_eval.cpp; tests/test_eval_datasets.cpp's
    # "dvanet_eval: ..." cases, about 10 s)
    *same_file("apps/dvanet_eval.cpp", EVAL, [
        ("eval_calib_doffs_dropped",
         "    cam = c.camera;\n",
         "    cam = {c.camera.focal, c.camera.baseline, 0.0};\n",
         "dvanet_eval --calib: the calibration's doffs dropped (depth f*b/d)"),
        ("eval_calib_range_dropped",
         "    range = ev::middlebury_depth_range({c});\n",
         "",
         "dvanet_eval --calib: no default depth range from calib.txt (WRDE not computed)"),
        ("eval_max_disp_gt_ignored",
         "run.max_disp_gt = std::isfinite(o.max_disp_gt) ? o.max_disp_gt : (o.maxdisp > 0 ? o.maxdisp : 192);",
         "run.max_disp_gt = (o.maxdisp > 0 ? o.maxdisp : 192);",
         "dvanet_eval (one pair): --max-disp-gt ignored"),
        ("eval_min_pixels_ignored",
         "    ev::enable_wrde(&run, cam, range, o.min_images, o.min_pixels);",
         "    ev::enable_wrde(&run, cam, range, o.min_images, 10);",
         "dvanet_eval (one pair): --min-pixels ignored"),
        ("eval_unit_ignored",
         "    if (o.unit.empty()) run.unit = \"mm\";",
         "    run.unit = \"mm\";",
         "dvanet_eval --calib: --unit ignored (always mm)"),
        ("eval_limit_plus_one",
         "pairs.resize(size_t(o.limit));",
         "pairs.resize(size_t(o.limit) + 1);",
         "dvanet_eval --limit N evaluates N + 1 pairs"),
        ("eval_final_pass_ignored",
         "  dopt.final_pass = o.final_pass;",
         "  dopt.final_pass = false;",
         "dvanet_eval --final-pass ignored (the clean pass read)"),
        ("eval_sgbm_ndisp_ignored",
         "  int sgbm_ndisp = o.sgbm_ndisp;",
         "  int sgbm_ndisp = 0;",
         "dvanet_eval --sgbm-ndisp ignored (the default numDisparities)"),
        ("eval_sgbm_block_ignored",
         "ev::run_sgbm(s.left, s.right, sgbm_ndisp, o.sgbm_block,",
         "ev::run_sgbm(s.left, s.right, sgbm_ndisp, 5,",
         "dvanet_eval --sgbm-block not passed to StereoSGBM (5 always)"),
        ("eval_device_ignored",
         "dvanet::ModelOptions{o.device, weights,",
         "dvanet::ModelOptions{0, weights,",
         "dvanet_eval --device ignored (device 0)"),
        ("eval_exit_device_error_2",
         "  } catch (const dvanet::DeviceError& e) {\n    std::fprintf(stderr, \"dvanet_eval: %s\\n\", dvanet::cli::one_line(e.what()).c_str());\n    return 3;",
         "  } catch (const dvanet::DeviceError& e) {\n    std::fprintf(stderr, \"dvanet_eval: %s\\n\", dvanet::cli::one_line(e.what()).c_str());\n    return 2;",
         "dvanet_eval: an OpenCL/device error exits 2 instead of 3"),
        ("eval_default_methods_no_sgbm",
         "    o.methods.push_back({MethodSpec::Sgbm, \"\", \"sgbm\"});\n  }\n  for",
         "  }\n  for",
         "dvanet_eval: the default methods (no --method, no --est-dir) are the model alone, not model,sgbm"),
    ]),
    # dvanet_cl: --focal/--baseline over --calib (apps/dvanet_cl/pair.cpp make_metric)
    ("calib_override_focal_ignored", "apps/dvanet_cl/pair.cpp",
     "  if (a.focal) m.focal = *a.focal;\n", "  if (a.focal && a.calib.empty()) m.focal = *a.focal;\n",
     DT("test_cli", 1, "dvanet_cl LEFT RIGHT with --calib*"), "--focal does not override --calib's focal length"),
    ("calib_override_baseline_ignored", "apps/dvanet_cl/pair.cpp",
     "  if (a.baseline) m.baseline = *a.baseline;\n", "  if (a.baseline && a.calib.empty()) m.baseline = *a.baseline;\n",
     DT("test_cli", 1, "dvanet_cl LEFT RIGHT with --calib*"), "--baseline does not override --calib's baseline"),
    # video (apps/dvanet_cl/video.cpp; tests/test_video.cpp)
    ("video_depth_doffs_dropped", "apps/dvanet_cl/video.cpp",
     "metric.focal, metric.baseline, metric.doffs)", "metric.focal, metric.baseline, 0.0)",
     DT("test_video", 1, "*MP4 cannot be written*"), "video --frames: per-frame depth without --doffs"),
    ("video_avi_fallback_dropped", "apps/dvanet_cl/video.cpp",
     '{".avi", cv::VideoWriter::fourcc(', '{".mp4", cv::VideoWriter::fourcc(',
     DT("test_video", 1, "*MP4 cannot be written*"), "video: no .avi fallback where MP4 cannot be written (exit 3)"),
    ("video_fps_not_divided", "apps/dvanet_cl/video.cpp",
     "fps_in / a.every", "fps_in",
     DT("test_video", 1, "*MP4 cannot be written*"), "video --every N: the output plays at the input's rate, not / N"),
    ("video_written_in_place", "apps/dvanet_cl/video.cpp",
     'tmp_ = dir / ("." + stem + "_disp_color" + tag + t.ext);', 'tmp_ = dir / (stem + "_disp_color" + t.ext);',
     DT("test_video", 1, "*killed with SIGKILL*"), "video: written under its final name (a killed run leaves a half video)"),
    ("video_early_end_discarded", "apps/dvanet_cl/video.cpp",
     "  if (video) video->commit();", "  if (video && src.early_end().empty()) video->commit();",
     DT("test_video", 1, "*ending early*"), "video: a right video ending early discards the colour video written so far"),
    ("video_odd_width_accepted", "apps/dvanet_cl/video.cpp",
     "if (f.cols % 2) throw", "if (false) throw",
     DT("test_video", 1, "*malformed videos*"), "video: an odd side-by-side width not refused"),
    # dvanet_tune (apps/dvanet_tune.cpp; tests/test_tuning.cpp "dvanet_tune --dry-run, ...", ~15 s)
    *same_file("apps/dvanet_tune.cpp", TUNE, [
        ("tune_dry_run_writes",
         "    if (dry) {\n      std::fputs(text.c_str(), stdout);\n      return 0;\n    }",
         "    if (dry) std::fputs(text.c_str(), stdout);",
         "dvanet_tune --dry-run writes the tuning file"),
        ("tune_no_layers_ignored",
         "        layers = false;",
         "        layers = true;",
         "dvanet_tune --no-layers still tunes and writes the per-layer table"),
        ("tune_failed_table_written",
         "      if (ok) {\n        best.layers = cand.layers;",
         "      if (true) {\n        best.layers = cand.layers;",
         "dvanet_tune writes a per-layer table that failed the self-test fixture"),
        ("tune_clblast_json_ignored",
         "    if (!imported.empty()) best.clblast_xgemm = imported;\n",
         "",
         "dvanet_tune --clblast-json read but its parameters never used"),
        ("tune_weights_ignored",
         "const std::string weights = weights_opt.empty() ? dvanet::cli::find_bundled_model() : weights_opt;",
         "const std::string weights = dvanet::cli::find_bundled_model();",
         "dvanet_tune --weights ignored (the table checked on the bundled model)"),
    ]),
    ("py_bgra_bgr_ignored", "python/src/model.cpp",
     "(bgr ? 2 - k : k)", "(bgr && c == 3 ? 2 - k : k)",
     PY("tests/python/test_model.py::test_input_conventions_give_identical_outputs"), "Python: bgr=True ignored for 4-channel (BGRA) arrays"),
    ("py_cache_dir_ignored", "python/src/model.cpp",
     "             o.cache_dir = cache_dir;\n", "",
     PY("tests/python/test_model.py::test_cache_dir_and_tuning_file"), "Python: Model(cache_dir=) ignored (the default cache used)"),
    ("py_tuning_file_ignored", "python/src/model.cpp",
     "             o.tuning_file = tuning_file;\n", "",
     PY("tests/python/test_model.py::test_cache_dir_and_tuning_file"), "Python: Model(tuning_file=) ignored"),
    ("py_profiling_ignored", "python/src/model.cpp",
     "             o.profiling = profiling;\n", "",
     PY("tests/python/test_plan.py::test_plan_layers_are_the_timed_layers"), "Python: Model(profiling=True) ignored (no layer_ms)"),
    ("py_peak_device_bytes_halved", "python/src/model.cpp",
     "return s.model->peak_device_bytes(); }", "return s.model->peak_device_bytes() / 2; }",
     PY("tests/python/test_plan.py::test_plan_layers_are_the_timed_layers"), "Python: Model.peak_device_bytes wrong (half the library's)"),
    # data and tool mutants
    ("fixture_shift_1.5e-3", "tests/data/e2e/official/disparity_fp64.npy", "@npy_add", 1.5e-3,
     NET, "the official float64 disparity shifted by +1.5e-3 px (what a wrong constant would do)"),
    ("bundled_bytes_flipped", "models/dvanet_synth.safetensors", "@flip", 4096,
     "^test_bundled$", "a few bytes of the bundled model's weights flipped"),
    ("oclgrind_pass_through", "(cmake)", "@oclgrind", None,
     "^oclgrind_", "oclgrind replaced by a pass-through to the normal driver"),
    ("oclgrind_pass_through_canary", "(cmake)", "@oclgrind", None,
     "^oclgrind_canary$", "the same, caught by the canary alone"),
]

# --quick (.ci/run stage 7): ten mutants that span the areas on cheap tests: a kernel (fp16 stores),
# host code (the left-right check, rectification, WRDE, the pickle allow-list), the apps (an exit
# code, --skip-existing's list, the temporaries' liveness check), the plan, and data (the bundled
# model's bytes).
QUICK = ["half_store_rtz_diff_volume", "lr_check_wrong_side", "rectify_right_with_left_maps", "wrde_relative_to_estimate",
         "pickle_allow_list_prefix", "exit_input_error_3", "skip_list_no_confidence", "temporaries_liveness_dropped",
         "plan_work_group", "bundled_bytes_flipped"]


def sh(cmd, cwd, log, env=None, check=True):
    with open(log, "a") as f:
        f.write(f"\n$ {cmd}\n")
        f.flush()
        r = subprocess.run(cmd, shell=True, cwd=cwd, stdout=f, stderr=subprocess.STDOUT, env=env)
    if check and r.returncode != 0:
        raise RuntimeError(f"`{cmd}` failed (exit {r.returncode}); see {log}")
    return r.returncode


def copy_tree(dst):
    files = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, check=True,
                           stdout=subprocess.PIPE).stdout.split(b"\0")
    keep = {f.decode() for f in files if f}
    # files that are no longer in the tree (moved or deleted since the last run) go
    for root, _, names in os.walk(dst):
        for n in names:
            rel = os.path.relpath(os.path.join(root, n), dst)
            if rel not in keep:
                os.remove(os.path.join(root, n))
    for f in files:
        if not f:
            continue
        rel = f.decode()
        s, d = os.path.join(REPO, rel), os.path.join(dst, rel)
        if not os.path.isfile(s):
            continue
        os.makedirs(os.path.dirname(d), exist_ok=True)
        if not os.path.exists(d) or open(s, "rb").read() != open(d, "rb").read():
            # A fresh mtime (not the source's, as copy2 would keep): an edit made while an earlier
            # scratch build was compiling is older than that build's objects, and make would keep
            # them, stale (a mismatched struct layout crashed test_network that way).
            shutil.copyfile(s, d)
            shutil.copymode(s, d)
    shared = os.path.join(os.path.dirname(REPO), "shared")
    link = os.path.join(os.path.dirname(dst), "shared")
    if os.path.isdir(shared) and not os.path.exists(link):
        os.symlink(shared, link)


def npy_add(path, delta):
    b = bytearray(open(path, "rb").read())
    assert b[:6] == b"\x93NUMPY" and b[6] == 1, path
    hl = struct.unpack("<H", b[8:10])[0]
    off = 10 + hl
    header = b[10:off].decode("latin1")
    assert "'<f8'" in header, header
    n = (len(b) - off) // 8
    vals = struct.unpack(f"<{n}d", b[off:])
    b[off:] = struct.pack(f"<{n}d", *[v + delta for v in vals])
    return bytes(b)


def flip(path, at):
    b = bytearray(open(path, "rb").read())
    n = struct.unpack("<Q", b[:8])[0]
    base = 8 + n + at  # inside the tensor data, away from the header
    for i in range(0, 64, 8):
        b[base + i] ^= 0x40
    return bytes(b)


def test_targets(build, tests):
    """Executables behind a mutant's tests: those of the ctest names a regex selects (ctest -N), the
    doctest target, or none for the Python package (built by pip)."""
    if not isinstance(tests, str):
        return [tests[1]] if tests[0] == "doctest" else []
    out = subprocess.run(["ctest", "-N", "-R", tests], cwd=build, stdout=subprocess.PIPE,
                         text=True).stdout
    names = [l.split(":", 1)[1].strip() for l in out.splitlines() if "Test" in l and "#" in l]
    targets = set()
    for n in names:
        if n == "oclgrind_fp16_gpu":
            targets.add("test_precision")  # the fp16 kernels under oclgrind (tests/CMakeLists.txt)
        elif n.startswith("oclgrind_"):
            targets.add("test_kernels_small")
        elif n.startswith("network_gpu_") or n == "asan_network_api":
            targets.add("test_network")
        elif n == "asan_self_test_fixture":
            targets.add("test_self_test")
        elif n.startswith("test_"):
            targets.add(n)
    return sorted(targets)


class Runner:
    def __init__(self, scratch):
        self.scratch = scratch
        self.src = os.path.join(scratch, "src")
        self.build = os.path.join(scratch, "build")
        self.log = os.path.join(scratch, "log.txt")
        self.env = dict(os.environ, DVANET_CL_CACHE_DIR=os.path.join(scratch, "cache"))
        self.launcher = ""
        if shutil.which("ccache"):
            self.env.update(CCACHE_BASEDIR=scratch, CCACHE_NOHASHDIR="true")
            self.launcher = "-DCMAKE_CXX_COMPILER_LAUNCHER=ccache -DCMAKE_C_COMPILER_LAUNCHER=ccache"
        self.venv = os.path.join(scratch, "venv")
        self.py_ready = False

    def sh(self, cmd, check=True, env=None):
        return sh(cmd, self.src, self.log, env or self.env, check)

    def configure(self, extra=""):
        self.sh(f"cmake -S {self.src} -B {self.build} -DCMAKE_BUILD_TYPE=Release {self.launcher} {extra}")

    def build_targets(self, targets, check=True):
        t = f" --target {' '.join(targets)}" if targets else ""
        return self.sh(f"cmake --build {self.build} -j2{t}", check=check)

    def py_install(self, check=True):
        """Builds the Python package from the scratch copy into the venv (made on first use)."""
        if not self.py_ready:
            if not os.path.exists(os.path.join(self.venv, "bin", "pytest")):
                self.sh(f"python3 -m venv {self.venv}")
                self.sh(f"{self.venv}/bin/pip install -q scikit-build-core nanobind numpy pytest")
            self.py_ready = True
        env = dict(self.env, CMAKE_ARGS=self.launcher)
        return self.sh(f"{self.venv}/bin/pip install -q --no-deps --no-build-isolation --force-reinstall "
                       f"-C build-dir={self.scratch}/build-py {self.src}", check=check, env=env)

    def run_tests(self, tests):
        """Exit status of the tests (0: all passed; TIMED_OUT: ctest failed only by timeouts)."""
        if isinstance(tests, str):
            start = os.path.getsize(self.log) if os.path.exists(self.log) else 0
            rc = self.sh(f"ctest --test-dir {self.build} -R '{tests}'", check=False)
            if rc != 0:
                with open(self.log, errors="replace") as f:
                    f.seek(start)
                    out = f.read()
                failed = re.findall(r"^\s*\d+ - \S+ \((\w[^)]*)\)$", out.split("The following tests FAILED:")[-1], re.M)
                if failed and all(x == "Timeout" for x in failed):
                    return TIMED_OUT
            return rc
        if tests[0] == "doctest":
            _, target, n, filt = tests
            env = dict(self.env, DVANET_TUNING="off")
            return self.sh(f"{self.src}/tests/run_doctest.sh {n} {self.build}/{target} ::: "
                           f"{shlex.quote('--test-case=' + filt)}",
                           check=False, env=env)
        # pytest from an empty folder, so that the installed package, not the source tree, is imported
        env = dict(self.env, DVANET_BUILD_DIR=self.build)
        args = " ".join(os.path.join(self.src, a) if a.startswith("tests/") else a for a in tests[1].split())
        return sh(f"{self.venv}/bin/pytest -q -p no:cacheprovider {args}", os.path.join(self.scratch, "pyrun"),
                  self.log, env, check=False)

    def build_for(self, tests):
        """Rebuilds what `tests` run (0: built)."""
        if not isinstance(tests, str) and tests[0] == "pytest":
            return self.py_install(check=False)
        return self.build_targets(test_targets(self.build, tests), check=False)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scratch", default="/tmp/dvanet-mutants")
    ap.add_argument("--only", default="")
    ap.add_argument("--quick", action="store_true", help=f"only the QUICK subset ({len(QUICK)} mutants)")
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--keep", action="store_true", help="keep the scratch folder afterwards")
    ap.add_argument("--seed-cache", default="",
                    help="copy this program cache (e.g. stage 1's) into the scratch cache first: entries are "
                         "keyed by source and options, so a mutated kernel is still compiled")
    args = ap.parse_args()
    ids = [m[0] for m in MUTANTS]
    dup = {i for i in ids if ids.count(i) > 1}
    if dup or not set(QUICK) <= set(ids):
        sys.exit(f"mutant list: duplicate ids {sorted(dup)}, unknown QUICK ids {sorted(set(QUICK) - set(ids))}")
    muts = MUTANTS
    if args.only or args.quick:
        want = set(args.only.split(",")) if args.only else set(QUICK)
        muts = [m for m in MUTANTS if m[0] in want]
        missing = want - {m[0] for m in muts}
        if missing:
            sys.exit(f"unknown mutant(s): {sorted(missing)}")
    if args.list:
        for m in muts:
            q = "q" if m[0] in QUICK else " "
            print(f"{q} {m[0]:34s} {m[1]:45s} {m[5]}  [{describe_tests(m[4])}]")
        return 0
    r = Runner(args.scratch)
    os.makedirs(r.src, exist_ok=True)
    os.makedirs(os.path.join(args.scratch, "pyrun"), exist_ok=True)
    copy_tree(r.src)
    if args.seed_cache and os.path.isdir(args.seed_cache):
        cache = os.path.join(args.scratch, "cache")
        os.makedirs(cache, exist_ok=True)
        for n in os.listdir(args.seed_cache):
            if n.endswith(".bin") and not os.path.exists(os.path.join(cache, n)):
                shutil.copy2(os.path.join(args.seed_cache, n), cache)
    t0 = time.time()
    r.configure()
    subset = len(muts) < len(MUTANTS)
    c_tests = [m[4] for m in muts if isinstance(m[4], str) or m[4][0] != "pytest"]
    py_tests = sorted({m[4][1] for m in muts if not isinstance(m[4], str) and m[4][0] == "pytest"})
    if subset:
        targets = sorted({t for tests in c_tests for t in test_targets(r.build, tests)})
        if targets:  # (none: Python mutants only, built by pip)
            r.build_targets(targets)
    else:
        r.build_targets([])
    print(f"scratch build ready in {time.time() - t0:.0f} s ({r.build}); log {r.log}", flush=True)
    # the unmutated tests must pass first, or the check means nothing
    regexes = sorted({t for t in c_tests if isinstance(t, str)})
    base = r.run_tests("|".join(regexes)) if regexes else 0
    for t in sorted({t for t in c_tests if not isinstance(t, str)}):
        base = base or r.run_tests(t)
    if py_tests:
        r.py_install()
        for t in py_tests:
            base = base or r.run_tests(PY(t))
    if base != 0:
        print("the tests fail WITHOUT any mutant: fix them first (see the log)")
        return 2
    print(f"unmutated tests pass ({time.time() - t0:.0f} s)", flush=True)
    results = []
    for mid, rel, old, new, tests, what in muts:
        t1 = time.time()
        status = "?"
        if old == "@oclgrind":
            fake = os.path.join(args.scratch, "fake_oclgrind")
            with open(fake, "w") as f:
                f.write("#!/bin/sh\n# pass-through: drop oclgrind's options, run the program on the normal driver\n"
                        "while [ $# -gt 0 ]; do case \"$1\" in --build-options) shift 2;; -*) shift;; *) break;; esac; done\n"
                        "exec \"$@\"\n")
            os.chmod(fake, 0o755)
            r.configure(f"-DDVANET_OCLGRIND={fake}")
            rc = r.run_tests(tests)
            real = shutil.which("oclgrind") or "DVANET_OCLGRIND-NOTFOUND"
            r.configure(f"-DDVANET_OCLGRIND={real}")
            status = "killed" if rc != 0 else "SURVIVED"
        else:
            path = os.path.join(r.src, rel)
            orig = open(path, "rb").read()
            if old == "@npy_add":
                mutated = npy_add(path, new)
            elif old == "@flip":
                mutated = flip(path, new)
            else:
                text = orig.decode()
                if text.count(old) != 1:
                    status = "STALE"
                    mutated = None
                else:
                    mutated = text.replace(old, new).encode()
            if mutated is not None:
                try:
                    open(path, "wb").write(mutated)
                    if r.build_for(tests) != 0:
                        status = "killed (build)"
                    else:
                        rc = r.run_tests(tests)
                        status = "TIMEOUT" if rc == TIMED_OUT else "killed" if rc != 0 else "SURVIVED"
                finally:
                    open(path, "wb").write(orig)
                    os.utime(path)
        dt = time.time() - t1
        print(f"{mid:34s} {status:15s} {dt:6.0f} s  {what}", flush=True)
        results.append({"id": mid, "file": rel, "status": status, "seconds": round(dt), "what": what,
                        "tests": describe_tests(tests)})
    # rebuild the unmutated tree so the scratch build is left consistent (the Python package is
    # reinstalled by the next run's baseline)
    if subset:
        targets = sorted({t for tests in c_tests for t in test_targets(r.build, tests)})
        if targets:
            r.build_targets(targets, check=False)
    else:
        r.build_targets([], check=False)
    k = sum(x["status"].startswith("killed") for x in results)
    sv = sum(x["status"] == "SURVIVED" for x in results)
    st = sum(x["status"] in ("STALE", "TIMEOUT") for x in results)
    json.dump({"results": results, "killed": k, "survived": sv, "stale": st,
               "seconds": round(time.time() - t0)}, open(os.path.join(args.scratch, "report.json"), "w"),
              indent=1)
    print(f"mutants: {k} killed, {sv} survived, {st} stale or timed out ({time.time() - t0:.0f} s)")
    if not args.keep and sv == 0 and st == 0:
        pass  # the scratch build is reused by the next run (incremental)
    return 0 if (sv == 0 and st == 0) else 1


if __name__ == "__main__":
    sys.exit(main())
