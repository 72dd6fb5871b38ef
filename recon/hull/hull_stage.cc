#include "recon/hull/hull_stage.h"

#include <chrono>
#include <cstdio>
#include <fstream>

#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include "model/mesh_cgal.h"
#include "model/mesh_io.h"
#include "recon/raycast/mesh_raster.h"
#include "recon/silhouette/silhouette.h"

namespace mocap {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

Status HullStageOptions::Validate() const {
  if (!hull.working_volume.isEmpty()) MOCAP_RETURN_IF_ERROR(hull.Validate().WithContext("hull"));
  return silhouettes.Validate();
}

Result<int> ChooseMinViews(const std::vector<Camera>& cameras) {
  const int n = static_cast<int>(cameras.size());
  if (n == 0) return InvalidArgument("hull: no cameras");
  int best = 0;
  double best_area = -1;
  for (int m = n; m >= std::min(n, 2); --m) {
    auto box = SharedFieldOfView(cameras, m);
    if (!box.ok()) continue;
    const Vec3 size = box->sizes();
    if (size.x() >= kPersonFootprint && size.y() >= kPersonFootprint) return m;
    if (size.x() * size.y() > best_area) {
      best_area = size.x() * size.y();
      best = m;
    }
  }
  if (best == 0) {
    return FailedPrecondition("hull: no floor region up to " + std::to_string(kSharedFieldTop) +
                              " m is seen by 2 cameras");
  }
  return best;
}

Result<HullStageReport> WriteHulls(const Capture& capture, const HullStageOptions& options,
                                   const fs::path& out_dir, const Progress& progress) {
  const auto t0 = Clock::now();
  MOCAP_RETURN_IF_ERROR(options.Validate());
  VisualHullOptions hull = options.hull;
  if (hull.min_views == 0) {
    MOCAP_ASSIGN_OR_RETURN(hull.min_views, ChooseMinViews(capture.cameras()));
  }
  if (hull.working_volume.isEmpty()) {
    MOCAP_ASSIGN_OR_RETURN(hull.working_volume,
                           SharedFieldOfView(capture.cameras(), hull.min_views));
  }
  MOCAP_RETURN_IF_ERROR(hull.Validate().WithContext("hull"));
  MOCAP_ASSIGN_OR_RETURN(
      const std::unique_ptr<FrameMasks> frame_masks,
      FrameMasks::Create(capture, options.masks_from, options.silhouettes, progress));
  std::error_code ec;
  fs::create_directories(out_dir / "hulls", ec);
  if (ec) return Internal((out_dir / "hulls").string() + ": cannot create folder: " + ec.message());

  HullStageReport report;
  report.working_volume = hull.working_volume;
  report.min_views = hull.min_views;
  for (const Camera& c : capture.cameras()) report.cameras.push_back(c.name);
  const int nc = capture.num_cameras(), nf = capture.num_frames();
  nlohmann::json frames = nlohmann::json::array();
  for (int k = 0; k < nf; ++k) {
    if (progress.Cancelled()) return Cancelled("hull: cancelled");
    HullFrameReport fr;
    fr.frame = capture.frame_index(k);
    const auto m0 = Clock::now();
    MOCAP_ASSIGN_OR_RETURN(const std::vector<cv::Mat> masks,
                           frame_masks->Masks(k, false, &fr.pixels_restored));
    fr.seconds_masks = std::chrono::duration<double>(Clock::now() - m0).count();
    const auto h0 = Clock::now();
    auto result = ComputeVisualHull(capture.cameras(), masks, hull);
    if (!result.ok()) return result.status().WithContext("frame " + std::to_string(fr.frame));
    fr.seconds_hull = std::chrono::duration<double>(Clock::now() - h0).count();
    fr.occupied_cells = result->occupied_cells;
    for (int64_t n : result->cells_tested) fr.cells_tested += n;
    fr.volume = result->volume;
    fr.area = result->area;
    const TriMesh& mesh = result->mesh;
    if (mesh.num_vertices() > 0) fr.height = mesh.V.col(2).maxCoeff();
    fr.components_found = result->components;
    // Every kept component and the largest dropped ones (a learned model's masks leave hundreds
    // of specks, which are only counted).
    constexpr int kListedComponents = 16;
    nlohmann::json components = nlohmann::json::array();
    for (size_t i = 0; i < result->components.size(); ++i) {
      const HullComponent& c = result->components[i];
      fr.components += c.kept ? 1 : 0;
      if (!c.kept && i >= kListedComponents) continue;
      const Eigen::AlignedBox3d& b = c.box;
      components.push_back(
          {{"kept", c.kept},
           {"cells", c.cells},
           {"volume_m3", c.volume},
           {"views_agreeing", c.views_agreeing},
           {"box",
            {{b.min().x(), b.min().y(), b.min().z()}, {b.max().x(), b.max().y(), b.max().z()}}}});
    }
    for (int c = 0; c < nc; ++c) {
      fr.view_iou.push_back(
          mesh.num_faces() > 0
              ? MaskIoU(RasteriseClosedSilhouette(capture.cameras()[c], mesh), masks[c])
              : 0.0);
    }
    if (options.write_meshes && mesh.num_faces() > 0) {
      char name[32];
      std::snprintf(name, sizeof(name), "%06d.ply", fr.frame);
      MOCAP_RETURN_IF_ERROR(WriteMesh(mesh, out_dir / "hulls" / name));
    }
    const HullTimings& t = result->timings;
    frames.push_back({{"frame", fr.frame},
                      {"seconds",
                       {{"masks", fr.seconds_masks},
                        {"hull", fr.seconds_hull},
                        {"distance_transforms", t.distance_transforms},
                        {"carve", t.carve},
                        {"grid", t.grid},
                        {"components", t.components},
                        {"extract", t.extract},
                        {"cleanup", t.cleanup},
                        {"remesh", t.remesh}}},
                      {"cells_tested", result->cells_tested},
                      {"occupied_cells", fr.occupied_cells},
                      {"volume_m3", fr.volume},
                      {"area_m2", fr.area},
                      {"height_m", fr.height},
                      {"components", fr.components},
                      {"components_found", result->components.size()},
                      {"components_dropped", result->components.size() - fr.components},
                      {"component_list", components},
                      {"vertices", mesh.num_vertices()},
                      {"silhouette_iou", fr.view_iou},
                      {"pixels_restored", fr.pixels_restored}});
    report.frames.push_back(fr);
    progress.Report("hull", (k + 1.0) / nf, "frame " + std::to_string(fr.frame));
  }
  report.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  const Eigen::AlignedBox3d& v = report.working_volume;
  nlohmann::json j = {
      {"format", "mocap.hull_report/1"},
      {"capture", capture.dir().string()},
      {"cameras", report.cameras},
      {"masks_from", frame_masks->from_capture() ? "masks" : "images"},
      {"voxel_size_m", hull.voxel_size},
      {"tolerance", hull.tolerance},
      {"min_views", hull.min_views},
      {"working_volume",
       {{v.min().x(), v.min().y(), v.min().z()}, {v.max().x(), v.max().y(), v.max().z()}}},
      {"seconds", report.seconds},
      {"frames", frames}};
  const fs::path path = out_dir / "report.json";
  const fs::path tmp = path.string() + ".tmp";
  {
    std::ofstream f(tmp);
    f << j.dump(1) << "\n";
    if (!f) return Internal(path.string() + ": cannot write");
  }
  fs::rename(tmp, path, ec);
  if (ec) return Internal(path.string() + ": " + ec.message());
  return report;
}

}  // namespace mocap
