// A progress line on the terminal: stage, bar, percentage, rate and time left.
#pragma once

#include <atomic>
#include <chrono>
#include <mutex>
#include <string>

#include "recon/progress.h"

namespace mocap::cli {

class TerminalProgress {
 public:
  explicit TerminalProgress(const std::atomic<bool>* cancel);
  // The sink to hand to a stage.
  const Progress& sink() const { return sink_; }
  // Ends the line.
  void Finish();

 private:
  void Update(const std::string& stage, double fraction, const std::string& message);

  Progress sink_;
  std::mutex mutex_;
  bool tty_ = false;
  bool open_line_ = false;
  std::string stage_;
  int last_percent_ = -1;
  std::chrono::steady_clock::time_point stage_start_;
};

}  // namespace mocap::cli
