// The `mocap` command-line program: one binary, one subcommand per job.
#include <CLI/CLI.hpp>

#include <atomic>
#include <csignal>
#include <cstdio>
#include <iostream>

#include "tools/mocap/commands.h"

namespace {

std::atomic<bool> g_cancel{false};

void OnSignal(int) { g_cancel.store(true); }

int Run(int argc, char** argv) {
  CLI::App app{
      "mocap: markerless volumetric motion capture from synchronised, calibrated multi-view "
      "video"};
  app.require_subcommand(1);
  app.set_version_flag("--version", std::string("mocap ") + MOCAP_VERSION);
  mocap::cli::Context context{&g_cancel};
  mocap::cli::AddSynthCommand(app, context);
  mocap::cli::AddDemoCommand(app, context);
  mocap::cli::AddConvertCalibCommand(app, context);
  mocap::cli::AddSilhouettesCommand(app, context);
  mocap::cli::AddHullCommand(app, context);
  mocap::cli::AddFitCommand(app, context);
  mocap::cli::AddServeCommand(app, context);
  mocap::cli::AddClientCommands(app, context);
  mocap::cli::AddRunCommand(app, context);
  mocap::cli::AddEvalCommand(app, context);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  return context.exit_code;
}

}  // namespace

int main(int argc, char** argv) {
  std::signal(SIGINT, OnSignal);
  std::signal(SIGTERM, OnSignal);
  try {
    return Run(argc, argv);
  } catch (const std::exception& e) {
    // Every stage returns errors as values; anything thrown is a defect, reported, not a crash.
    std::fprintf(stderr, "mocap: internal error: %s\n", e.what());
  } catch (...) {
    std::fprintf(stderr, "mocap: internal error\n");
  }
  return 70;
}
