// Subcommands of the `mocap` program. Each Add*Command registers its options and a callback
// that runs the job and stores the process exit code in the context.
#pragma once

#include <atomic>

namespace CLI {
class App;
}

namespace mocap::cli {

struct Context {
  const std::atomic<bool>* cancel = nullptr;  // set on Ctrl-C
  int exit_code = 0;
};

void AddSynthCommand(CLI::App& app, Context& context);
void AddDemoCommand(CLI::App& app, Context& context);
void AddConvertCalibCommand(CLI::App& app, Context& context);
void AddSilhouettesCommand(CLI::App& app, Context& context);
void AddHullCommand(CLI::App& app, Context& context);
void AddFitCommand(CLI::App& app, Context& context);

}  // namespace mocap::cli
