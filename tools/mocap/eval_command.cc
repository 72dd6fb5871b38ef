// `mocap eval`: a result folder compared with a synthetic capture's truth (eval.json and a
// table on the terminal).
#include <CLI/CLI.hpp>

#include <iostream>
#include <memory>
#include <string>

#include "recon/eval/eval.h"
#include "tools/mocap/commands.h"

namespace mocap::cli {

void AddEvalCommand(CLI::App& app, Context& context) {
  auto* cmd = app.add_subcommand(
      "eval",
      "compare a result folder with a synthetic capture's truth: joint errors (MPJPE, "
      "PA-MPJPE), joint angles, silhouette IoU, foot sliding (eval.json)");
  auto result = std::make_shared<std::string>();
  auto truth = std::make_shared<std::string>();
  auto out = std::make_shared<std::string>();
  auto opts = std::make_shared<EvalOptions>();
  cmd->add_option("--result", *result, "result folder (joints.json, report.json, body.glb)")
      ->required();
  cmd->add_option("--truth", *truth, "the synthetic capture, or its truth/ folder")->required();
  cmd->add_option("--out", *out, "eval.json to write; default RESULT/eval.json");
  cmd->add_option("--iou-step", opts->iou_frame_step,
                  "silhouette IoU and surface distance on every N-th tracked frame; 0: neither")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_option("--off-threshold", opts->off_threshold,
                  "a valid frame with a larger MPJPE counts as off (m)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->callback([result, truth, out, opts, &context] {
    auto report = EvaluateResult(*result, *truth, *opts);
    if (!report.ok()) {
      std::cerr << "mocap eval: " << report.status().ToString() << "\n";
      context.exit_code = 1;
      return;
    }
    const std::filesystem::path path =
        out->empty() ? std::filesystem::path(*result) / "eval.json" : std::filesystem::path(*out);
    std::cout << FormatEvalReport(*report);
    const Status written = WriteEvalJson(*report, path);
    if (!written.ok()) {
      std::cerr << "mocap eval: " << written.ToString() << "\n";
      context.exit_code = 1;
      return;
    }
    std::cout << "wrote " << path.string() << "\n";
  });
}

}  // namespace mocap::cli
