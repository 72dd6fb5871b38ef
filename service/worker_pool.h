// The workers: threads that take queued jobs from the store and run the pipeline on them, with
// progress and cancellation wired through. Nothing here runs on an RPC thread.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "model/status.h"
#include "recon/pipeline/pipeline.h"
#include "service/artifact_store.h"
#include "service/job_events.h"
#include "service/job_store.h"
#include "service/limits.h"

namespace mocap {

// What a worker runs: RunPipeline in the server, something small and fast in tests.
using PipelineFunction =
    std::function<Result<PipelineReport>(const PipelineOptions& options, const Progress& progress)>;

struct WorkerPoolOptions {
  int workers = 1;  // threads running jobs, >= 0 (0: jobs are accepted but not run); default 1
  std::chrono::milliseconds poll{500};  // idle workers look at the store this often; 500 ms
  // A running job's progress is written to the store at most this often (events go to
  // watchers every time); default 250 ms.
  std::chrono::milliseconds progress_interval{250};
  ServiceLimits limits;  // for checking stored options again

  Status Validate() const;
};

class WorkerPool {
 public:
  WorkerPool(JobStore* store, const ArtifactStore* artifacts, JobEvents* events,
             PipelineFunction pipeline, std::string node, WorkerPoolOptions options);
  ~WorkerPool();  // Drain(0)
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;

  void Start();
  // A job was queued: wake an idle worker now rather than at its next poll.
  void Wake();
  // Asks the running job `id` (if it runs here) to stop; it ends cancelled.
  void Cancel(const std::string& id);
  // Stops taking jobs. Running jobs get `grace` to finish; then they are interrupted and put back
  // in the queue, to resume from their finished stages when a server starts again. Returns when
  // every worker has ended.
  void Drain(std::chrono::milliseconds grace);
  // Jobs running now.
  int running();

 private:
  struct Running {
    std::atomic<bool> cancel{false};          // handed to the pipeline
    std::atomic<bool> user_cancelled{false};  // CancelJob, as opposed to a drain
  };

  void Loop();
  void RunJob(JobRecord job);

  JobStore* const store_;
  const ArtifactStore* const artifacts_;
  JobEvents* const events_;
  const PipelineFunction pipeline_;
  const std::string node_;
  const WorkerPoolOptions options_;

  std::mutex mutex_;
  std::condition_variable wake_;                           // for idle workers
  std::condition_variable idle_;                           // a job ended (for Drain)
  bool stopping_ = false;                                  // guarded by mutex_
  bool interrupting_ = false;                              // guarded by mutex_
  std::map<std::string, std::shared_ptr<Running>> running_;  // guarded by mutex_
  std::vector<std::thread> threads_;
};

}  // namespace mocap
