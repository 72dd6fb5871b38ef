// The embedded job store: one SQLite database in WAL mode, so that a crash of the process never
// loses a committed job and readers do not block the writer.
#pragma once

#include <filesystem>
#include <memory>
#include <mutex>

#include "service/job_store.h"

struct sqlite3;

namespace mocap {

class SqliteJobStore : public JobStore {
 public:
  // Opens (creating if needed) the database file `path` and its schema.
  static Result<std::unique_ptr<SqliteJobStore>> Open(const std::filesystem::path& path);
  ~SqliteJobStore() override;

  Result<std::pair<JobRecord, bool>> Create(const JobRecord& job, int max_queued) override;
  Result<JobRecord> Get(const std::string& tenant, const std::string& id) override;
  Result<JobPage> List(const std::string& tenant, const JobFilter& filter, int page_size,
                       const std::string& page_token) override;
  Result<std::optional<JobRecord>> ClaimNext(const std::string& node) override;
  Result<bool> UpdateProgress(const std::string& id, const ProgressUpdate& progress) override;
  Status Finish(const std::string& id, JobState state, const std::string& error,
                const std::string& result) override;
  Result<JobRecord> RequestCancel(const std::string& tenant, const std::string& id,
                                  const std::string& error) override;
  Status Delete(const std::string& tenant, const std::string& id) override;
  Result<int> RequeueRunning(const std::string& node) override;
  Status Requeue(const std::string& id) override;
  Status PutUpload(const UploadRecord& upload) override;
  Result<UploadRecord> GetUpload(const std::string& tenant, const std::string& id) override;

 private:
  SqliteJobStore(sqlite3* db, std::filesystem::path path);
  Result<JobRecord> GetLocked(const std::string& tenant, const std::string& id);

  // One connection, used under mutex_: SQLite serialises writers anyway, and a single
  // connection keeps every transaction's view simple.
  std::mutex mutex_;
  sqlite3* db_;  // guarded by mutex_
  std::filesystem::path path_;
};

}  // namespace mocap
