// `mocap batch`: every capture folder under a root submitted once (the idempotency key comes from
// the capture's path and content, so a second run submits nothing new), at most N in flight,
// results fetched next to each capture or under --out, transient failures retried with back-off,
// and a summary. A finished capture's result folder holds .mocap-batch (the key): a run that was
// stopped carries on with the rest.
#pragma once

#include <atomic>
#include <filesystem>
#include <ostream>
#include <string>
#include <vector>

#include "model/status.h"
#include "service/client.h"

namespace mocap::cli {

struct BatchOptions {
  std::filesystem::path root;  // searched for folders holding intri.yml (required)
  std::filesystem::path out;   // results under OUT/<relative path>; empty: <capture>-<kind>
  PipelineKind kind = PipelineKind::kMotion;  // what each job computes, default motion
  int in_flight = 2;  // captures processed at once, >= 1; default 2
  int retries = 5;    // retries of a transient failure (unavailable, limits), default 5
  double backoff_seconds = 0.5;  // first back-off, doubled each retry; default 0.5 s
};

struct BatchItem {
  std::string capture;  // relative to the root
  std::string job_id;
  std::string outcome;  // "done", "failed", "skipped"
  std::string detail;   // failure reason, or where the result is
};

struct BatchSummary {
  std::vector<BatchItem> items;  // sorted by capture
  int done = 0, failed = 0, skipped = 0;
};

// Capture folders under root (folders holding intri.yml; their insides are not searched), sorted.
std::vector<std::filesystem::path> FindCaptures(const std::filesystem::path& root);
// The idempotency key of a capture: "batch-" + SHA-256 over the kind, the path relative to the
// root, and every file's relative path, size and content.
Result<std::string> CaptureKey(const std::filesystem::path& root,
                               const std::filesystem::path& capture, PipelineKind kind);

Result<BatchSummary> RunBatch(CaptureClient& client, const BatchOptions& options,
                              const std::atomic<bool>* cancel);
void PrintBatchSummary(const BatchSummary& summary, std::ostream& out);

}  // namespace mocap::cli
