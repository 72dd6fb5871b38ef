#include "service/worker_pool.h"

#include <exception>
#include <fstream>
#include <utility>

#include "service/proto_convert.h"
#include "service/service_log.h"

namespace fs = std::filesystem;

namespace mocap {
namespace {

// The job's log: appended line by line, flushed after each, so that it is whole up to its last
// line whatever happens to the process.
class JobLog {
 public:
  explicit JobLog(const fs::path& path) : out_(path, std::ios::app) {}
  void Line(const std::string& line) {
    std::lock_guard<std::mutex> lock(mutex_);
    out_ << LogTimestamp() << " " << line << "\n";
    out_.flush();
  }

 private:
  std::mutex mutex_;
  std::ofstream out_;
};

}  // namespace

Status WorkerPoolOptions::Validate() const {
  if (workers < 0 || workers > 64) return InvalidArgument("--workers: must be in [0, 64]");
  if (poll.count() <= 0) return InvalidArgument("worker poll interval must be > 0");
  if (progress_interval.count() < 0) return InvalidArgument("progress interval must be >= 0");
  return limits.Validate();
}

WorkerPool::WorkerPool(JobStore* store, const ArtifactStore* artifacts, JobEvents* events,
                       PipelineFunction pipeline, std::string node, WorkerPoolOptions options)
    : store_(store),
      artifacts_(artifacts),
      events_(events),
      pipeline_(std::move(pipeline)),
      node_(std::move(node)),
      options_(std::move(options)) {}

WorkerPool::~WorkerPool() { Drain(std::chrono::milliseconds(0)); }

void WorkerPool::Start() {
  for (int i = 0; i < options_.workers; ++i) threads_.emplace_back([this] { Loop(); });
}

void WorkerPool::Wake() { wake_.notify_one(); }

void WorkerPool::Cancel(const std::string& id) {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = running_.find(id);
  if (it == running_.end()) return;
  it->second->user_cancelled.store(true);
  it->second->cancel.store(true);
}

int WorkerPool::running() {
  std::lock_guard<std::mutex> lock(mutex_);
  return static_cast<int>(running_.size());
}

void WorkerPool::Drain(std::chrono::milliseconds grace) {
  {
    std::unique_lock<std::mutex> lock(mutex_);
    stopping_ = true;
    wake_.notify_all();
    idle_.wait_for(lock, grace, [this] { return running_.empty(); });
    interrupting_ = true;
    for (auto& [id, run] : running_) run->cancel.store(true);
  }
  for (std::thread& t : threads_) {
    if (t.joinable()) t.join();
  }
  threads_.clear();
}

void WorkerPool::Loop() {
  while (true) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (stopping_) return;
    }
    Result<std::optional<JobRecord>> claimed = store_->ClaimNext(node_);
    if (claimed.ok() && claimed->has_value()) {
      RunJob(std::move(**claimed));
      continue;
    }
    if (!claimed.ok()) ServiceLog("worker: " + claimed.status().ToString());
    std::unique_lock<std::mutex> lock(mutex_);
    if (stopping_) return;
    wake_.wait_for(lock, options_.poll);
  }
}

void WorkerPool::RunJob(JobRecord job) {
  auto run = std::make_shared<Running>();
  {
    std::lock_guard<std::mutex> lock(mutex_);
    running_[job.id] = run;
    // A drain that started while this job was being claimed interrupts it at once.
    if (interrupting_) run->cancel.store(true);
  }
  std::error_code ec;
  fs::create_directories(artifacts_->ResultDir(job.id), ec);
  JobLog log(artifacts_->LogPath(job.id));
  log.Line("attempt " + std::to_string(job.attempts) + " on node " + node_ + ": " +
           PipelineKindName(job.kind) + " of " + job.capture_dir);
  ServiceLog("job " + job.id + " (" + job.tenant + "): started, attempt " +
             std::to_string(job.attempts));
  events_->Publish({job, ""});

  // Outcome of the run, filled below.
  JobState state = JobState::kFailed;
  std::string error_blob, result_blob;
  bool requeue = false;

  v1::JobOptions wire;
  std::vector<FieldViolation> violations;
  Result<PipelineOptions> options = Status(Internal("unset"));
  if (!wire.ParseFromString(job.options)) {
    options = DataLoss("job " + job.id + ": stored options are unreadable");
  } else {
    options = ToPipelineOptions(wire, job.kind, options_.limits, &violations);
  }
  if (!options.ok()) {
    error_blob = ToProtoStatus(options.status(), {"", {}, violations}).SerializeAsString();
    log.Line("failed: " + options.status().ToString());
  } else {
    PipelineOptions p = std::move(options).value();
    p.capture_dir = job.capture_dir;
    p.out_dir = artifacts_->ResultDir(job.id);
    // A job that ran before (killed or drained) keeps the whole outputs of its finished stages.
    p.resume = job.attempts > 1;
    (void)artifacts_->RemoveTemporaries(job.id);
    if (p.resume) log.Line("resuming from the outputs of the earlier attempt");

    std::mutex progress_mutex;
    JobRecord snapshot = job;  // guarded by progress_mutex
    auto last_store = std::chrono::steady_clock::now() - options_.progress_interval;
    std::string last_stage;
    Progress progress;
    progress.cancel = &run->cancel;
    progress.report = [&](const std::string& stage, double fraction, const std::string& message) {
      JobEvent event;
      bool write = false;
      {
        std::lock_guard<std::mutex> lock(progress_mutex);
        snapshot.stage = stage;
        snapshot.fraction = fraction;
        snapshot.message = message;
        snapshot.frame = FrameOfMessage(message);
        const auto now = std::chrono::steady_clock::now();
        write = stage != last_stage || fraction >= 1.0 ||
                now - last_store >= options_.progress_interval;
        if (write) last_store = now;
        last_stage = stage;
        event.job = snapshot;
      }
      log.Line(stage + " " + std::to_string(static_cast<int>(fraction * 100 + 0.5)) + "% " +
               message);
      event.log = stage + ": " + message;
      events_->Publish(event);
      if (write) {
        Result<bool> cancel = store_->UpdateProgress(
            job.id, {event.job.stage, fraction, event.job.frame, message});
        // The flag in the store reaches a worker on another machine sharing the store.
        if (cancel.ok() && *cancel) {
          run->user_cancelled.store(true);
          run->cancel.store(true);
        }
      }
    };

    Result<PipelineReport> report = Status(Internal("unset"));
    try {
      report = pipeline_(p, progress);
    } catch (const std::exception& e) {
      report = Internal(std::string("the pipeline threw: ") + e.what());
    } catch (...) {
      report = Internal("the pipeline threw an unknown exception");
    }

    if (report.ok()) {
      state = JobState::kSucceeded;
      v1::JobResult result;
      Result<std::vector<ArtifactFile>> files = artifacts_->ListResult(job.id);
      if (files.ok()) {
        for (const ArtifactFile& f : *files) {
          auto* a = result.add_artifacts();
          a->set_path(f.path);
          a->set_size_bytes(f.size_bytes);
        }
      }
      for (const std::string& s : report->stages_run) result.add_stages_run(s);
      for (const std::string& s : report->stages_resumed) result.add_stages_resumed(s);
      result.set_frames(report->frames);
      result.set_valid_frames(report->valid_frames);
      result.set_seconds(report->seconds);
      result_blob = result.SerializeAsString();
      log.Line("succeeded: " + std::to_string(result.artifacts_size()) + " files in " +
               std::to_string(report->seconds) + " s");
    } else if (report.status().code() == StatusCode::kCancelled && !run->user_cancelled.load()) {
      requeue = true;  // a drain: the next server resumes it
      log.Line("interrupted by a shutdown; queued again to resume");
    } else if (report.status().code() == StatusCode::kCancelled) {
      state = JobState::kCancelled;
      error_blob = ToProtoStatus(Cancelled("job " + job.id + " was cancelled during " +
                                           (last_stage.empty() ? "start-up" : last_stage)))
                       .SerializeAsString();
      log.Line("cancelled");
    } else {
      ErrorDetails details;
      if (!last_stage.empty()) details.metadata["stage"] = last_stage;
      details.metadata["job"] = job.id;
      error_blob = ToProtoStatus(report.status(), details).SerializeAsString();
      log.Line("failed: " + report.status().ToString());
    }
  }

  Status stored = requeue ? store_->Requeue(job.id)
                          : store_->Finish(job.id, state, error_blob, result_blob);
  if (!stored.ok()) ServiceLog("job " + job.id + ": " + stored.ToString());
  ServiceLog("job " + job.id + ": " + (requeue ? "queued again" : JobStateName(state)));
  Result<JobRecord> final_job = store_->Get("", job.id);
  if (final_job.ok()) events_->Publish({*final_job, ""});
  {
    std::lock_guard<std::mutex> lock(mutex_);
    running_.erase(job.id);
  }
  idle_.notify_all();
}

}  // namespace mocap
