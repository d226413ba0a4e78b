// Stereo rectification from a calibration (no OpenCV types in this header).
//
//   auto cal = dvanet::load_stereo_calibration({"intrinsics.yml", "extrinsics.yml"});  // or one file
//   dvanet::Rectifier rect(cal, width, height);   // the images' size
//   dvanet::ImageRGB8 l, r;
//   rect.rectify(left, right, &l, &r);            // then model.run(l, r)
//   // depth Z = rect.focal() * rect.baseline() / d, in T's unit, in the rectified left camera's frame
//
// The calibration is what cv::stereoCalibrate returns, in OpenCV's conventions: K1, K2 the 3x3
// camera matrices, D1, D2 the distortion coefficients (4, 5, 8, 12 or 14 values, OpenCV's order
// k1 k2 p1 p2 [k3 [k4 k5 k6 [s1 s2 s3 s4 [tx ty]]]]), and R, T the rotation and translation taking a
// point from the left camera's coordinates to the right camera's (X2 = R X1 + T). Rectification is
// cv::stereoRectify with CALIB_ZERO_DISPARITY (both rectified views share the principal point, so
// doffs = 0) and alpha 0 (only valid pixels, zoomed in), at the images' own size, then
// cv::initUndistortRectifyMap + bilinear cv::remap (pixels outside the source become black).
#pragma once
#include "dvanet/export.hpp"
#include <array>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "dvanet/dvanet.hpp"

namespace dvanet {

struct StereoCalibration {
  std::array<double, 9> K1{}, K2{};  // row-major 3x3 camera matrices
  std::vector<double> D1, D2;        // distortion coefficients (may be empty: none)
  std::array<double, 9> R{};         // row-major 3x3 rotation, left camera -> right camera
  std::array<double, 3> T{};         // translation, left camera -> right camera (the depth's unit)
  int image_width = 0, image_height = 0;  // the size it was calibrated at; 0 = not stated
};

// Reads OpenCV FileStorage files (YAML or XML as cv::FileStorage writes them; read by a strict
// reader of that subset, src/io/filestorage.hpp) and merges their keys: K1 (or M1), D1, K2 (or
// M2), D2, R (3x3, or a Rodrigues 3-vector), T, optional image_width and image_height (or
// image_size: [w, h]). Several files, e.g. intrinsics.yml + extrinsics.yml of OpenCV's stereo
// calibration sample, are read in order; a key given in two files must have the same value. Throws
// InputError naming the file and the key: unreadable or unparsable file, missing key, a matrix of
// the wrong size or type, a non-finite value, a camera matrix that is not [fx s cx; 0 fy cy; 0 0 1]
// with fx, fy > 0, an R that is not a rotation, T = 0.
DVANET_API StereoCalibration load_stereo_calibration(const std::vector<std::string>& files);

// The same from in-memory file contents: {name shown in errors, text} per file.
DVANET_API StereoCalibration parse_stereo_calibration(const std::vector<std::pair<std::string, std::string>>& files);

class DVANET_API Rectifier {
 public:
  // Throws InputError when the calibration states an image size other than width x height, when
  // the rig is vertical (|T_y| > |T_x|), or when the right camera is not to the right of the left
  // one (the baseline would be negative: swap the inputs).
  Rectifier(const StereoCalibration& calibration, int width, int height);
  ~Rectifier();
  Rectifier(Rectifier&&) noexcept;
  Rectifier& operator=(Rectifier&&) noexcept;

  // Both views rectified (same size as the input). InputError when a view is not width x height.
  void rectify(const ImageRGB8& left, const ImageRGB8& right, ImageRGB8* left_out, ImageRGB8* right_out) const;

  int width() const;
  int height() const;
  // The rectified projection: focal length (pixels) and principal point of P1, baseline
  // -P2(0,3) / P2(0,0) (T's unit). Depth Z = focal() * baseline() / disparity.
  double focal() const;
  double baseline() const;
  double cx() const;
  double cy() const;
  // cv::stereoRectify's results, row-major: R1, R2 (3x3), P1, P2 (3x4), Q (4x4).
  std::array<double, 9> R1() const;
  std::array<double, 9> R2() const;
  std::array<double, 12> P1() const;
  std::array<double, 12> P2() const;
  std::array<double, 16> Q() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace dvanet
