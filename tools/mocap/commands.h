// Subcommands of the `mocap` program. Each Add*Command registers its options and a callback
// that runs the job and stores the process exit code in the context.
#pragma once

#include <atomic>

namespace CLI {
class App;
}

namespace mocap {
struct PipelineOptions;
}

namespace mocap::cli {

struct Context {
  const std::atomic<bool>* cancel = nullptr;  // set on Ctrl-C
  int exit_code = 0;
};

// Runs the pipeline with a progress line; prints what was done. Returns the exit code (0, 1 on
// failure, 130 when cancelled). `who` prefixes messages ("mocap run").
int RunPipelineOnTerminal(const PipelineOptions& options, Context& context, const char* who);

void AddSynthCommand(CLI::App& app, Context& context);
void AddDemoCommand(CLI::App& app, Context& context);
void AddConvertCalibCommand(CLI::App& app, Context& context);
void AddSilhouettesCommand(CLI::App& app, Context& context);
void AddHullCommand(CLI::App& app, Context& context);
void AddFitCommand(CLI::App& app, Context& context);
void AddServeCommand(CLI::App& app, Context& context);
// submit, jobs, watch, fetch, cancel, batch: clients of `mocap serve`.
void AddClientCommands(CLI::App& app, Context& context);
void AddRunCommand(CLI::App& app, Context& context);
void AddEvalCommand(CLI::App& app, Context& context);

}  // namespace mocap::cli
