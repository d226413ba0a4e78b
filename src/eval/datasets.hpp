// Dataset readers of dvanet_eval: disparity files (PFM, 16-bit KITTI PNG, .npy), masks, KITTI and
// Middlebury calibration, and the pair lists of KITTI 2012/2015, Middlebury 2014, RSRD (dense
// subset) and Scene Flow.
//
// Layouts (ROOT is what --dataset NAME ROOT names):
//   kitti2015 / kitti2012: ROOT or ROOT/training holds image_2 + image_3 (or colored_0 + colored_1,
//     or image_0 + image_1), disp_occ_0 / disp_noc_0 (KITTI 2012: disp_occ / disp_noc), and the
//     calib_cam_to_cam (2015: P_rect_02/03 lines) or calib (2012: P2/P3, P0/P1 for image_0/1)
//     folders. Pairs: the left images NAME.png that have a ground truth NAME.png ("000000_10").
//     Disparity PNG: 16-bit, value / 256, 0 = invalid.
//   middlebury: ROOT is a scene folder or holds scene folders, each with im0.png, im1.png,
//     disp0.pfm (or disp0GT.pfm; inf = invalid), calib.txt and optionally mask0nocc.png
//     (255 = non-occluded, 128 = occluded, 0 = unknown).
//   rsrd: the dense subset. Folders left_half/right_half/disparity_half/depth_half (the 960x540
//     images the paper uses; train/<sequence>/... or test/...) are found anywhere below ROOT (4
//     levels); full-resolution left/right/disparity/depth folders are halved on reading (images by
//     area averaging, disparity and depth by taking every second pixel, disparity divided by 2).
//     Images .jpg, disparity and depth 16-bit PNG (/256; depth in m). The paper's crop: the top 28
//     rows are removed (540 -> 512 rows, 512 x 960 as in the original test pipeline).
//   sceneflow: ROOT holds disparity/ and frames_cleanpass/ (or frames_finalpass/); every
//     disparity/.../left/NAME.pfm is a pair with frames_*/.../left/NAME.png and .../right/NAME.png
//     (FlyingThings3D, Monkaa and Driving layouts alike).
#pragma once
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "dvanet/dvanet.hpp"
#include "dvanet/errors.hpp"

namespace dvanet::eval {

enum class DatasetKind { Kitti2015, Kitti2012, Middlebury, Rsrd, SceneFlow };

// "kitti2015", "kitti2012", "middlebury", "rsrd", "sceneflow"; throws InputError listing them.
DatasetKind parse_dataset_kind(const std::string& name);
const char* dataset_name(DatasetKind kind);

struct Disparity {
  int width = 0, height = 0;
  std::vector<float> data;  // height x width, rows top to bottom
};

// Reads a disparity map, by extension: .pfm (first channel), .png (16-bit gray, value / 256; an
// 8-bit PNG is refused as ambiguous), .npy (float or integer, shape (H, W) or (1, H, W)).
// ground_truth: invalid pixels (non-finite, and 0 in PNGs) become 0, the library's "no ground
// truth"; otherwise (an estimate) values are returned as stored. Throws InputError naming the file.
Disparity read_disparity(const std::string& path, bool ground_truth);

// Reads a validity mask (8-bit PNG or any OpenCV format, first channel; or .npy) of the given size:
// 1 where the mask is 255 (Middlebury's mask0nocc "non-occluded"), or where it is 1 when the mask's
// largest value is 1 (0/1 masks); 0 elsewhere. Throws InputError naming the file (missing, wrong
// size).
std::vector<uint8_t> read_mask(const std::string& path, int width, int height);

// A stereo camera: depth z = focal * baseline / (d + doffs).
struct Camera {
  double focal = 0, baseline = 0, doffs = 0;
  bool known() const { return focal > 0 && baseline > 0; }
};

// KITTI calibration: the projection matrices named `left_key` and `right_key` ("P_rect_02",
// "P_rect_03" for KITTI 2015's calib_cam_to_cam; "P2", "P3" for KITTI 2012's calib), 12 numbers
// each. focal = P_left[0], baseline = (P_left[3] - P_right[3]) / focal (m). Throws InputError
// naming the file and key.
Camera read_kitti_calib(const std::string& path, const std::string& left_key, const std::string& right_key);

// Middlebury calib.txt through io::read_calib, plus vmin / vmax when present (NaN otherwise).
struct MiddleburyCalib {
  Camera camera;
  int ndisp = 0;
  double vmin = std::numeric_limits<double>::quiet_NaN();
  double vmax = std::numeric_limits<double>::quiet_NaN();
};
MiddleburyCalib read_middlebury_calib(const std::string& path);

struct PairSpec {
  std::string name;  // how precomputed estimates are named: scene (Middlebury) or image stem
  std::string key;   // relative path without extension, unique in the dataset ("TEST/A/0000/left/0006")
  bool name_unique = true;  // false when another pair has the same name (Scene Flow stems)
  std::string left, right, gt;
  std::string noc_mask;  // Middlebury mask0nocc.png when present
  std::string depth;     // RSRD depth PNG when present
  std::string calib;     // KITTI calib or Middlebury calib.txt when present
  Camera camera;         // from the calib file when there is one; else unknown
  int ndisp = 0;         // Middlebury
  double vmin = std::numeric_limits<double>::quiet_NaN(), vmax = std::numeric_limits<double>::quiet_NaN();
  bool halve = false;    // RSRD full-resolution folders: halve on reading
};

struct DatasetOptions {
  bool noc = false;  // KITTI: disp_noc*; Middlebury: only mask0nocc == 255 (needs the mask)
  bool final_pass = false;  // Scene Flow: frames_finalpass instead of frames_cleanpass
};

// The pairs of a dataset, sorted by key. Throws InputError naming the root and the folders looked
// for when nothing is found.
std::vector<PairSpec> list_pairs(DatasetKind kind, const std::string& root, const DatasetOptions& options);

// One loaded pair in the frame the metrics use.
struct Sample {
  ImageRGB8 left, right;
  Disparity gt;                // 0 = no ground truth
  std::vector<uint8_t> mask;   // extra validity (1 = use), empty = every pixel with a ground truth
  std::vector<float> depth;    // RSRD ground-truth depth (m) when present, else empty
  // The frame estimates may also come in: the size of the pair as stored (after RSRD halving) and
  // where this sample lies in it (the RSRD crop, --crop).
  int src_width = 0, src_height = 0, off_x = 0, off_y = 0;
};

// Loads a pair; applies the dataset's conventions (invalid -> 0, noc masks, RSRD halving and crop).
// Throws InputError naming the file on any problem, and when the views and the ground truth differ
// in size.
Sample load_sample(DatasetKind kind, const PairSpec& pair, const DatasetOptions& options);

// Crops a sample to x, y, w, h (inside it; InputError otherwise).
void crop_sample(Sample* s, int x, int y, int w, int h);

// The rows of the paper's RSRD crop (removed from the top).
inline constexpr int kRsrdCropTop = 28;

// The precomputed estimate of `pair` in `dir`: DIR/KEY.{pfm,png,npy}, then DIR/NAME.{pfm,png,npy}
// when the name is unique. "" when there is none.
std::string find_estimate(const std::string& dir, const PairSpec& pair);

// Reads an estimate (read_disparity, as stored) and brings it into the sample's frame: as is when
// it has the sample's size, cropped when it has the source frame's size; InputError otherwise.
Disparity load_estimate(const std::string& path, const Sample& sample);

// Default cameras and depth ranges (docs/design.md, "Default cameras and depth ranges"; defaults.cpp).
struct DepthRange {
  double zmin = 0, zmax = 0, res = 0;
  bool known() const { return res > 0 && zmax > zmin; }
};
// KITTI 719 px / 0.537 m; RSRD 1001.46 px / 0.1188 m; Scene Flow 1050 px / 1.0 (synthetic);
// Middlebury: none (every scene has its calib.txt).
Camera default_camera(DatasetKind kind);
// KITTI 7..50 m, res 0.15 m (the evaluation code; the paper's text says 0.40 m); RSRD 2..8 m, 0.15 m;
// Scene Flow: none (the paper reports no WRDE there). Middlebury: from the scenes' calibration,
// see middlebury_depth_range().
DepthRange default_depth_range(DatasetKind kind, const std::vector<PairSpec>& pairs);
// Middlebury default: over all scenes, zmin = f*b / (vmax + doffs) and zmax = f*b / (vmin + doffs)
// when calib.txt has vmin/vmax, else f*b / (ndisp + doffs) and f*b / (ndisp / 10 + doffs) (mm: the
// disparities assumed to span ndisp/10..ndisp; ndisp 256 when absent); zmin rounded
// down and zmax up to 100 mm; res the smallest of 10, 20, 25, 50, 100, 200, 250, 500, 1000 mm giving
// at most 60 bins. Motorcycle (vmin 7, vmax 60): 2100..5100 mm, 50 mm bins.
DepthRange middlebury_depth_range(const std::vector<MiddleburyCalib>& scenes);

}  // namespace dvanet::eval
