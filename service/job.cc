#include "service/job.h"

#include <chrono>
#include <cstdio>
#include <random>

namespace mocap {

const char* JobStateName(JobState state) {
  switch (state) {
    case JobState::kQueued:
      return "queued";
    case JobState::kRunning:
      return "running";
    case JobState::kSucceeded:
      return "succeeded";
    case JobState::kFailed:
      return "failed";
    case JobState::kCancelled:
      return "cancelled";
  }
  return "unknown";
}

Result<JobState> ParseJobState(const std::string& name) {
  for (JobState s : {JobState::kQueued, JobState::kRunning, JobState::kSucceeded,
                     JobState::kFailed, JobState::kCancelled}) {
    if (name == JobStateName(s)) return s;
  }
  return InvalidArgument("unknown job state '" + name +
                         "' (expected queued, running, succeeded, failed or cancelled)");
}

std::string NewId() {
  // random_device reads the kernel's entropy source (getrandom) on Linux: ids cannot be
  // predicted from earlier ones.
  thread_local std::random_device device;
  const uint64_t hi = device(), lo = device();
  char buf[17];
  std::snprintf(buf, sizeof(buf), "%016llx", static_cast<unsigned long long>((hi << 32) ^ lo));
  return buf;
}

int64_t NowMs() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

}  // namespace mocap
