#include "tools/mocap/terminal_progress.h"

#include <unistd.h>

#include <algorithm>
#include <cstdio>

namespace mocap::cli {

TerminalProgress::TerminalProgress(const std::atomic<bool>* cancel) {
  tty_ = isatty(fileno(stderr)) != 0;
  sink_.cancel = cancel;
  sink_.report = [this](const std::string& stage, double fraction, const std::string& message) {
    Update(stage, fraction, message);
  };
}

void TerminalProgress::Update(const std::string& stage, double fraction,
                              const std::string& message) {
  std::lock_guard<std::mutex> lock(mutex_);
  const auto now = std::chrono::steady_clock::now();
  if (stage != stage_) {
    if (open_line_) std::fputc('\n', stderr);
    open_line_ = false;
    stage_ = stage;
    stage_start_ = now;
    last_percent_ = -1;
  }
  fraction = std::clamp(fraction, 0.0, 1.0);
  const int percent = static_cast<int>(fraction * 100.0);
  // Without a terminal, one line per 10%; on a terminal, redraw on every change.
  if (!tty_ && percent / 10 == last_percent_ / 10 && percent != 100) return;
  if (tty_ && percent == last_percent_ && percent != 100) return;
  last_percent_ = percent;
  const double elapsed = std::chrono::duration<double>(now - stage_start_).count();
  const double left = fraction > 0.01 ? elapsed * (1 - fraction) / fraction : 0.0;
  const int width = 24;
  const int filled = static_cast<int>(fraction * width);
  std::string bar(filled, '#');
  bar.resize(width, '.');
  std::fprintf(stderr, "%s%-8s [%s] %3d%%  %s  %.0fs elapsed, %.0fs left%s", tty_ ? "\r" : "",
               stage.c_str(), bar.c_str(), percent, message.c_str(), elapsed, left,
               tty_ ? "\033[K" : "\n");
  open_line_ = tty_;
  std::fflush(stderr);
}

void TerminalProgress::Finish() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (open_line_) std::fputc('\n', stderr);
  open_line_ = false;
}

}  // namespace mocap::cli
