// Where jobs and uploads live between the RPC that creates them and the worker that runs them.
// An interface, so that a database shared by several machines can replace the embedded SQLite
// one (sqlite_job_store.h); every method is safe to call from any thread.
#pragma once

#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "model/status.h"
#include "service/job.h"

namespace mocap {

struct JobFilter {
  std::vector<JobState> states;      // any of these, empty = any
  std::vector<PipelineKind> kinds;   // any of these, empty = any
  std::string idempotency_key;       // exactly this, empty = any
};

struct JobPage {
  std::vector<JobRecord> jobs;  // newest first
  std::string next_page_token;  // empty on the last page
};

// The latest progress of a running job.
struct ProgressUpdate {
  std::string stage;
  double fraction = 0;
  int frame = -1;
  std::string message;
};

class JobStore {
 public:
  virtual ~JobStore() = default;

  // Inserts `job` (id, tenant and create time set by the caller) as queued. If the tenant already
  // has a job with the same non-empty idempotency key, returns that one instead and false.
  // ResourceExhausted when the tenant already has `max_queued` queued jobs (0 = no limit).
  virtual Result<std::pair<JobRecord, bool>> Create(const JobRecord& job, int max_queued) = 0;
  // The job `id` of `tenant` (any tenant when empty); NotFound otherwise.
  virtual Result<JobRecord> Get(const std::string& tenant, const std::string& id) = 0;
  // A page of the tenant's jobs, newest first; page_token from the previous page or empty.
  virtual Result<JobPage> List(const std::string& tenant, const JobFilter& filter,
                               int page_size, const std::string& page_token) = 0;
  // Takes the oldest queued job, marks it running on `node` and counts the attempt; nullopt
  // when none is queued. Two callers never get the same job.
  virtual Result<std::optional<JobRecord>> ClaimNext(const std::string& node) = 0;
  // Records a running job's progress; returns whether its cancellation was requested.
  virtual Result<bool> UpdateProgress(const std::string& id, const ProgressUpdate& progress) = 0;
  // Ends a running job: state succeeded, failed or cancelled, with the serialized error or
  // result. FailedPrecondition if it is not running.
  virtual Status Finish(const std::string& id, JobState state, const std::string& error,
                        const std::string& result) = 0;
  // A queued job becomes cancelled at once with `error` (a serialized mocap.v1.Status); a
  // running one is flagged for its worker. A finished job is returned unchanged.
  virtual Result<JobRecord> RequestCancel(const std::string& tenant, const std::string& id,
                                          const std::string& error) = 0;
  // Removes a finished job; FailedPrecondition while it is queued or running.
  virtual Status Delete(const std::string& tenant, const std::string& id) = 0;
  // Puts the jobs that `node` was running back in the queue (after a crash of that node);
  // returns how many.
  virtual Result<int> RequeueRunning(const std::string& node) = 0;
  // Puts one running job back in the queue (its run was interrupted on purpose: a drain).
  virtual Status Requeue(const std::string& id) = 0;

  virtual Status PutUpload(const UploadRecord& upload) = 0;
  // The upload `id` of `tenant`; NotFound otherwise.
  virtual Result<UploadRecord> GetUpload(const std::string& tenant, const std::string& id) = 0;
};

}  // namespace mocap
