// A capture job as the service stores it: who asked, for what, and where it has got to.
#pragma once

#include <cstdint>
#include <string>

#include "model/status.h"
#include "recon/pipeline/pipeline.h"

namespace mocap {

enum class JobState { kQueued = 1, kRunning = 2, kSucceeded = 3, kFailed = 4, kCancelled = 5 };

// "queued", "running", "succeeded", "failed", "cancelled".
const char* JobStateName(JobState state);
Result<JobState> ParseJobState(const std::string& name);
// Succeeded, failed or cancelled: the job will not change any more.
inline bool IsTerminal(JobState s) {
  return s == JobState::kSucceeded || s == JobState::kFailed || s == JobState::kCancelled;
}

// One row of the job store. The blobs are serialized mocap.v1 messages, so the store needs no
// protobuf code and a newer server reads an older row.
struct JobRecord {
  std::string id;      // 16 lower-case hex digits, unguessable
  std::string tenant;  // owner
  PipelineKind kind = PipelineKind::kMotion;
  JobState state = JobState::kQueued;
  std::string capture_upload_id;       // set when the capture came as an upload
  std::string capture_path;            // or the server-side path as given
  std::string capture_dir;             // the resolved capture folder the worker reads
  std::string options;                 // serialized mocap.v1.JobOptions
  std::string idempotency_key;         // empty = none
  std::string display_name;            // free text
  int64_t create_time_ms = 0;          // Unix time (ms)
  int64_t start_time_ms = 0;           // of the latest attempt, 0 = never started
  int64_t end_time_ms = 0;             // 0 = not done
  std::string stage;                   // latest progress: stage name
  double fraction = 0;                 // of the stage, [0, 1]
  int frame = -1;                      // capture frame the message is about, -1 = none
  std::string message;                 // latest progress message
  int attempts = 0;                    // runs started
  bool cancel_requested = false;       // CancelJob was called while it ran
  std::string error;                   // serialized mocap.v1.Status (failed, cancelled)
  std::string result;                  // serialized mocap.v1.JobResult (succeeded)
  std::string node;                    // the server that runs it (while running)
};

// A capture archive received and extracted.
struct UploadRecord {
  std::string id;      // 16 hex digits
  std::string tenant;  // owner
  std::string capture_dir;  // the extracted capture folder
  std::string sha256;       // of the archive
  int64_t size_bytes = 0;   // of the archive
  int files = 0;            // extracted
  std::string cameras;      // comma-separated camera names of the capture
  int64_t create_time_ms = 0;
};

// A fresh random id: 16 lower-case hex digits from the kernel's entropy source.
std::string NewId();
// Milliseconds since the Unix epoch.
int64_t NowMs();

}  // namespace mocap
