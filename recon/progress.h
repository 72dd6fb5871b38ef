// Progress reporting and cancellation shared by every stage: (stage, fraction, message).
#pragma once

#include <atomic>
#include <functional>
#include <string>

namespace mocap {

struct Progress {
  // Called with the stage name, the stage's completed fraction in [0, 1] and a message.
  std::function<void(const std::string& stage, double fraction, const std::string& message)> report;
  // Set by the caller to ask the stage to stop between units of work.
  const std::atomic<bool>* cancel = nullptr;

  void Report(const std::string& stage, double fraction, const std::string& message) const {
    if (report) report(stage, fraction, message);
  }
  bool Cancelled() const { return cancel != nullptr && cancel->load(); }
};

}  // namespace mocap
