// Importers for calibration files written by other systems, converted to Camera (camera.h:
// world to camera, metres, OpenCV distortion k1 k2 p1 p2 k3).
//
// Qualisys (.qca.txt, XML). Per <camera>, attributes in any order:
//   serial                 camera name
//   viewrotation           must be 0 (images stored as displayed; other values are refused)
//   <fov_video left top right bottom>  the video window in sensor pixels, inclusive: the image is
//                          (right - left + 1) x (bottom - top + 1) pixels
//   <transform x y z r11 .. r33>  camera position in the world (millimetres) and a rotation whose
//                          rows are the camera axes in the world, with the camera looking along
//                          its -Z axis and image up along +Y (measured on the Pose2Sim demo file:
//                          the -Z axes of its 4 cameras meet within 9 cm, 3.3-3.8 m in front of
//                          each; the rows' other signs or the columns miss by metres). Hence
//                          R = diag(1, -1, -1) * [r], T = -R * position / 1000.
//   <intrinsic focalLengthU focalLengthV centerPointU centerPointV skew ...>  in 1/64 pixel
//                          (sensor sub-pixel units): fx = focalLengthU / 64, cx = centerPointU / 64
//                          - left, likewise V with top; skew / 64 goes to K(0, 1).
//                          radialDistortion1..3 -> k1 k2 k3 and tangentalDistortion1..2 -> p1 p2,
//                          each divided by QualisysReadOptions::distortion_divisor (64). That is
//                          the convention of Pose2Sim, which writes OpenCV coefficients times 64
//                          and divides by 64 on reading; the demo file was written that way (its
//                          focallength attribute is focalLengthU / 64 times 5.54e-3 mm, the pixel
//                          size Pose2Sim's converter assumes).
//   A camera with active="0" is kept (the file lists the rig; callers can drop it by name).
// The videos of a rig may be smaller than the calibrated window: in the Pose2Sim demo the
// window is 1088x1920 for all 4 cameras while cam01.mp4 and cam02.mp4 decode at 1080x1920 (1088
// is a whole number of 16-pixel coding blocks; 1080 is not). QualisysReadOptions::video_dir reads
// each camera's frame size from its video; a smaller frame is taken to be the window cropped at
// the right and bottom (as video coders crop), so K is unchanged. This matches Pose2Sim's reader,
// which uses the file's window and K.
//
// Pose2Sim / anipose TOML: one table per camera (any name) with name = "...", size = [w, h],
// matrix = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], distortions = [k1, k2, p1, p2] (k3 = 0; a fifth
// value is read as k3), rotation = [rx, ry, rz] (Rodrigues, world to camera), translation =
// [tx, ty, tz] (metres), fisheye = false (true is refused: the camera model is a pinhole). A
// [metadata] table is ignored. The parser accepts this TOML subset: tables, key = value with
// strings, numbers, booleans and nested arrays, and # comments.
//
// CMU Panoptic calibration_<seq>.json: {"cameras": [{"name", "type", "resolution": [w, h], "K":
// 3x3, "distCoef": 5 values, "R": 3x3 world to camera, "t": [[tx], [ty], [tz]] centimetres}]}
// (t may also be [tx, ty, tz]). Matrices are arrays of rows.
//
// Rotations that are orthonormal within the options' tolerance are snapped to the nearest
// rotation; every returned camera passes Camera::Validate(). Every error names the file, the
// camera and the field, and what was expected.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "model/status.h"
#include "recon/camera/camera.h"

namespace mocap {

struct QualisysReadOptions {
  // Folder with one video per camera, <serial>.<ext> for ext in mp4, avi, mov, mkv; default empty
  // (sizes from the file's fov_video). When set, a missing or unreadable video is an error, and a
  // frame larger than the window, or more than 16 pixels smaller in either dimension, is an error.
  std::filesystem::path video_dir;
  // The file's distortion coefficients are divided by this (dimensionless); default 64, Pose2Sim's
  // convention (see above). 1 reads them as OpenCV coefficients.
  double distortion_divisor = 64.0;
  // Largest absolute element error of R^T R - I (dimensionless) accepted before snapping; default
  // 1e-4 (the files print 16 digits, but hand-edited rigs carry fewer).
  double rotation_tolerance = 1e-4;

  Status Validate() const;
};

struct PanopticReadOptions {
  // Keep only cameras whose "type" equals this ("hd", "vga", "kinect-color"); default empty: all.
  std::string camera_type;
  // Largest absolute element error of R^T R - I (dimensionless) accepted before snapping; default
  // 1e-4.
  double rotation_tolerance = 1e-4;

  Status Validate() const;
};

Result<std::vector<Camera>> ReadQualisysCalibration(const std::filesystem::path& path,
                                                    const QualisysReadOptions& options = {});

Result<std::vector<Camera>> ReadTomlCalibration(const std::filesystem::path& path);

// Pose2Sim / anipose TOML text of the cameras (tables [cam_<i>] in order, then [metadata]).
// Every camera must pass Camera::Validate() and have k3 = 0 unless `keep_k3` (then a fifth
// distortion value is written, which ReadTomlCalibration reads back).
Result<std::string> CamerasToToml(const std::vector<Camera>& cameras, bool keep_k3 = false);

Result<std::vector<Camera>> ReadPanopticCalibration(const std::filesystem::path& path,
                                                    const PanopticReadOptions& options = {});

// Picks the reader: a folder with intri.yml and extri.yml (EasyMocap), a name ending in .qca.txt
// (Qualisys), .toml, or .json (Panoptic); other names are recognised by content ("<calibration"
// XML, or a "[section]" line). Default options for each reader.
Result<std::vector<Camera>> ImportCalibration(const std::filesystem::path& path);

}  // namespace mocap
