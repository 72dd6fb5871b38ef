// `mocap convert-calib`: another rig's calibration to EasyMocap intri.yml / extri.yml.
#include <CLI/CLI.hpp>

#include <cstdio>
#include <filesystem>
#include <iostream>

#include "recon/camera/calibration_import.h"
#include "recon/camera/calibration_io.h"
#include "tools/mocap/commands.h"

namespace mocap::cli {

void AddConvertCalibCommand(CLI::App& app, Context& context) {
  auto* cmd = app.add_subcommand(
      "convert-calib",
      "convert a calibration (Qualisys .qca.txt, Pose2Sim/anipose .toml, CMU Panoptic .json, or "
      "an EasyMocap folder) to EasyMocap intri.yml and extri.yml");
  auto in = std::make_shared<std::filesystem::path>();
  auto out = std::make_shared<std::filesystem::path>();
  cmd->add_option("IN", *in, "calibration file or folder")->required();
  auto videos = std::make_shared<std::filesystem::path>();
  cmd->add_option("--out", *out, "folder for intri.yml and extri.yml")->required();
  cmd->add_option("--video-dir", *videos,
                  "Qualisys: take each camera's image size from its video in this folder");
  cmd->callback([in, out, videos, &context] {
    Result<std::vector<Camera>> cameras = std::vector<Camera>();
    if (!videos->empty()) {
      QualisysReadOptions qo;
      qo.video_dir = *videos;
      cameras = ReadQualisysCalibration(*in, qo);
    } else {
      cameras = ImportCalibration(*in);
    }
    if (!cameras.ok()) {
      std::cerr << "mocap convert-calib: " << cameras.status().ToString() << "\n";
      context.exit_code = 1;
      return;
    }
    std::error_code ec;
    std::filesystem::create_directories(*out, ec);
    if (ec) {
      std::cerr << "mocap convert-calib: " << out->string() << ": " << ec.message() << "\n";
      context.exit_code = 1;
      return;
    }
    const Status st = WriteEasyMocapCalibration(*cameras, *out / "intri.yml", *out / "extri.yml");
    if (!st.ok()) {
      std::cerr << "mocap convert-calib: " << st.ToString() << "\n";
      context.exit_code = 1;
      return;
    }
    for (const Camera& c : *cameras) {
      const Vec3 centre = c.Centre();
      std::printf("camera %s: %dx%d, f = %.1f px, centre (%.3f, %.3f, %.3f) m\n", c.name.c_str(),
                  c.width, c.height, c.K(0, 0), centre.x(), centre.y(), centre.z());
    }
    std::printf("wrote %s and %s\n", (*out / "intri.yml").c_str(), (*out / "extri.yml").c_str());
  });
}

}  // namespace mocap::cli
