// A client of the capture-job service for the command line (`mocap submit`, `jobs`, `watch`,
// `fetch`, `cancel`, `batch`) and the tests. gRPC stays behind the pimpl.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "model/status.h"
#include "recon/pipeline/pipeline.h"
#include "service/artifact_store.h"
#include "service/job.h"

namespace mocap {

struct ClientOptions {
  std::string address;  // host:port of the server (required)
  std::string token;    // bearer token (required)
  bool tls = false;     // connect with TLS, default off
  std::filesystem::path tls_ca;  // PEM roots to trust with TLS; empty: the system's
  std::chrono::milliseconds timeout{30000};  // deadline of unary calls; default 30 s

  Status Validate() const;
};

// A job as the client sees it.
struct JobInfo {
  std::string id;
  PipelineKind kind = PipelineKind::kMotion;
  JobState state = JobState::kQueued;
  bool done = false;
  std::string display_name;
  std::string idempotency_key;
  std::string stage;  // latest progress
  double fraction = 0;
  int frame = -1;
  std::string message;
  int attempts = 0;
  Status error;                         // failed or cancelled: why
  std::vector<ArtifactFile> artifacts;  // succeeded: the result folder
  std::vector<std::string> stages_resumed;
  int frames = 0;
  double seconds = 0;  // the pipeline's wall clock
  int64_t create_time_ms = 0;
  int64_t start_time_ms = 0;
  int64_t end_time_ms = 0;
};

struct UploadInfo {
  std::string id;
  int64_t size_bytes = 0;
  int files = 0;
  std::vector<std::string> cameras;
};

// The options a client may set (each unset one keeps the server's default).
struct SubmitOptions {
  std::optional<int> first_frame;
  std::optional<int> end_frame;
  std::optional<int> frame_step;
  std::vector<std::string> cameras;
  std::optional<int> fit_frames;
  std::optional<int> candidate_frames;
  std::optional<bool> write_overlays;
  std::optional<double> hull_voxel;  // hull stage voxel (m)
  bool write_hulls = false;
};

struct SubmitRequest {
  std::string upload_id;    // one of these two
  std::string server_path;
  PipelineKind kind = PipelineKind::kMotion;
  SubmitOptions options;
  std::string idempotency_key;
  std::string display_name;
};

struct JobListing {
  std::vector<JobInfo> jobs;
  std::string next_page_token;
};

class CaptureClient {
 public:
  static Result<std::unique_ptr<CaptureClient>> Connect(const ClientOptions& options);
  ~CaptureClient();

  // Uploads a capture: a folder (packed into a temporary .tar.gz first) or an archive file.
  // `progress` gets (bytes sent, total).
  Result<UploadInfo> Upload(const std::filesystem::path& capture,
                            const std::function<void(int64_t, int64_t)>& progress = {});
  Result<JobInfo> Submit(const SubmitRequest& request);
  Result<JobInfo> Get(const std::string& id);
  Result<JobListing> List(int page_size, const std::string& page_token,
                          const std::vector<JobState>& states = {},
                          const std::string& idempotency_key = "");
  Result<JobInfo> Cancel(const std::string& id);
  Status Delete(const std::string& id);
  // Follows the job until it is done (or `cancel` is set, then kCancelled), calling `on_event`
  // with each state and the line it logged; returns the final job.
  Result<JobInfo> Watch(const std::string& id,
                        const std::function<void(const JobInfo&, const std::string&)>& on_event,
                        const std::atomic<bool>* cancel = nullptr);
  // Downloads one artifact ("job.log" or a result path) to `dest`, resuming from `dest`.part if
  // it exists, checking the digest, and renaming when whole.
  Status Download(const std::string& id, const std::string& path,
                  const std::filesystem::path& dest);
  // Downloads a succeeded job's whole result folder into `out_dir` (and job.log); files already
  // whole there with the right size are kept. Returns the number of files fetched.
  Result<int> Fetch(const std::string& id, const std::filesystem::path& out_dir);

  struct Impl;

 private:
  explicit CaptureClient(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// --kind: "hulls", "body" or "motion" (PipelineKindName gives the names back).
Result<PipelineKind> ParseJobKindFlag(const std::string& name);

}  // namespace mocap
