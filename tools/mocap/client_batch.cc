#include "tools/mocap/client_batch.h"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <mutex>
#include <thread>

#include "service/sha256.h"

namespace fs = std::filesystem;

namespace mocap::cli {
namespace {

constexpr const char* kMarker = ".mocap-batch";

bool Transient(const Status& s) {
  return s.code() == StatusCode::kUnavailable || s.code() == StatusCode::kResourceExhausted;
}

// Runs `fn` until it succeeds, fails for good, or the retries are spent.
template <typename Fn>
auto WithRetries(const BatchOptions& o, const std::atomic<bool>* cancel, Fn fn) -> decltype(fn()) {
  double wait = o.backoff_seconds;
  for (int attempt = 0;; ++attempt) {
    auto r = fn();
    if (r.ok() || !Transient(r.status()) || attempt >= o.retries) return r;
    if (cancel && cancel->load()) return r;
    std::this_thread::sleep_for(std::chrono::milliseconds(static_cast<int64_t>(wait * 1000)));
    wait *= 2;
  }
}

std::string ReadMarker(const fs::path& dir) {
  std::ifstream in(dir / kMarker);
  std::string key;
  in >> key;
  return key;
}

}  // namespace

std::vector<fs::path> FindCaptures(const fs::path& root) {
  std::vector<fs::path> found;
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(root, ec); !ec && it != fs::end(it);
       it.increment(ec)) {
    if (!it->is_directory()) continue;
    const std::string name = it->path().filename().string();
    if (!name.empty() && name[0] == '.') {
      it.disable_recursion_pending();
      continue;
    }
    if (fs::is_regular_file(it->path() / "intri.yml")) {
      found.push_back(it->path());
      it.disable_recursion_pending();
    }
  }
  if (fs::is_regular_file(root / "intri.yml")) found.push_back(root);
  std::sort(found.begin(), found.end());
  return found;
}

Result<std::string> CaptureKey(const fs::path& root, const fs::path& capture, PipelineKind kind) {
  Sha256 sha;
  sha.Update(std::string(PipelineKindName(kind)) + "\n" +
             capture.lexically_relative(root).generic_string() + "\n");
  std::vector<fs::path> files;
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(capture, ec); !ec && it != fs::end(it);
       it.increment(ec)) {
    if (it->path().filename().string().rfind('.', 0) == 0) {
      if (it->is_directory()) it.disable_recursion_pending();
      continue;
    }
    if (it->is_regular_file()) files.push_back(it->path());
  }
  if (ec) return Internal(capture.string() + ": " + ec.message());
  std::sort(files.begin(), files.end());
  for (const fs::path& f : files) {
    MOCAP_ASSIGN_OR_RETURN(const std::string digest, Sha256File(f));
    sha.Update(f.lexically_relative(capture).generic_string() + " " +
               std::to_string(fs::file_size(f)) + " " + digest + "\n");
  }
  return "batch-" + sha.HexDigest().substr(0, 48);
}

Result<BatchSummary> RunBatch(CaptureClient& client, const BatchOptions& o,
                              const std::atomic<bool>* cancel) {
  if (!fs::is_directory(o.root)) return NotFound(o.root.string() + ": not a folder");
  if (o.in_flight < 1) return InvalidArgument("--in-flight: must be >= 1");
  const std::vector<fs::path> captures = FindCaptures(o.root);
  if (captures.empty()) return NotFound(o.root.string() + ": no capture folders (with intri.yml)");
  std::vector<BatchItem> items(captures.size());
  std::mutex mutex;
  size_t next = 0;
  int finished = 0;
  auto report = [&] {
    int done = 0, failed = 0, skipped = 0;
    for (const BatchItem& it : items) {
      done += it.outcome == "done";
      failed += it.outcome == "failed";
      skipped += it.outcome == "skipped";
    }
    std::fprintf(stderr, "batch: %d/%zu finished (%d done, %d failed, %d skipped)\n", finished,
                 items.size(), done, failed, skipped);
  };
  auto process = [&](size_t i) {
    const fs::path& capture = captures[i];
    BatchItem& item = items[i];
    item.capture = capture.lexically_relative(o.root).generic_string();
    if (item.capture == ".") item.capture = capture.filename().string();
    const fs::path result =
        o.out.empty() ? fs::path(capture.string() + "-" + PipelineKindName(o.kind))
                      : o.out / capture.lexically_relative(o.root);
    Result<std::string> key = CaptureKey(o.root, capture, o.kind);
    if (!key.ok()) {
      item.outcome = "failed";
      item.detail = key.status().message();
      return;
    }
    if (ReadMarker(result) == *key) {
      item.outcome = "skipped";
      item.detail = "result already in " + result.string();
      return;
    }
    // The key finds a job submitted by an earlier run, so nothing is uploaded twice.
    Result<JobListing> existing =
        WithRetries(o, cancel, [&] { return client.List(1, "", {}, *key); });
    std::string id;
    if (existing.ok() && !existing->jobs.empty()) {
      id = existing->jobs.front().id;
    } else {
      Result<UploadInfo> up = WithRetries(o, cancel, [&] { return client.Upload(capture); });
      if (!up.ok()) {
        item.outcome = "failed";
        item.detail = up.status().message();
        return;
      }
      SubmitRequest req;
      req.upload_id = up->id;
      req.kind = o.kind;
      req.idempotency_key = *key;
      req.display_name = item.capture;
      Result<JobInfo> job = WithRetries(o, cancel, [&] { return client.Submit(req); });
      if (!job.ok()) {
        item.outcome = "failed";
        item.detail = job.status().message();
        return;
      }
      id = job->id;
    }
    item.job_id = id;
    Result<JobInfo> done = WithRetries(o, cancel, [&] { return client.Watch(id, {}, cancel); });
    if (!done.ok()) {
      item.outcome = "failed";
      item.detail = done.status().message();
      return;
    }
    if (done->state != JobState::kSucceeded) {
      item.outcome = "failed";
      item.detail = std::string(JobStateName(done->state)) + ": " + done->error.message();
      return;
    }
    Result<int> fetched = WithRetries(o, cancel, [&] { return client.Fetch(id, result); });
    if (!fetched.ok()) {
      item.outcome = "failed";
      item.detail = fetched.status().message();
      return;
    }
    std::ofstream(result / kMarker) << *key << "\n";
    item.outcome = "done";
    item.detail = result.string();
  };
  std::vector<std::thread> threads;
  for (int t = 0; t < std::min<int>(o.in_flight, static_cast<int>(captures.size())); ++t) {
    threads.emplace_back([&] {
      while (true) {
        size_t i;
        {
          std::lock_guard<std::mutex> lock(mutex);
          if (next >= captures.size() || (cancel && cancel->load())) return;
          i = next++;
        }
        process(i);
        std::lock_guard<std::mutex> lock(mutex);
        ++finished;
        report();
      }
    });
  }
  for (std::thread& t : threads) t.join();
  BatchSummary summary;
  for (BatchItem& it : items) {
    if (it.outcome.empty()) continue;  // not started: stopped by Ctrl-C
    summary.done += it.outcome == "done";
    summary.failed += it.outcome == "failed";
    summary.skipped += it.outcome == "skipped";
    summary.items.push_back(std::move(it));
  }
  if (cancel && cancel->load()) return Cancelled("batch: stopped; run it again to carry on");
  return summary;
}

void PrintBatchSummary(const BatchSummary& s, std::ostream& out) {
  char line[512];
  std::snprintf(line, sizeof(line), "%-32s  %-7s  %-16s  %s\n", "CAPTURE", "OUTCOME", "JOB",
                "DETAIL");
  out << line;
  for (const BatchItem& it : s.items) {
    std::snprintf(line, sizeof(line), "%-32s  %-7s  %-16s  %s\n", it.capture.c_str(),
                  it.outcome.c_str(), it.job_id.c_str(), it.detail.c_str());
    out << line;
  }
  out << s.done << " done, " << s.failed << " failed, " << s.skipped << " skipped\n";
}

}  // namespace mocap::cli
