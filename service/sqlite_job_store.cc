#include "service/sqlite_job_store.h"

#include <sqlite3.h>

#include <cstdlib>
#include <utility>

namespace mocap {
namespace {

constexpr const char* kSchema = R"sql(
CREATE TABLE IF NOT EXISTS jobs (
  seq INTEGER PRIMARY KEY AUTOINCREMENT,
  id TEXT NOT NULL UNIQUE,
  tenant TEXT NOT NULL,
  kind INTEGER NOT NULL,
  state INTEGER NOT NULL,
  capture_upload_id TEXT NOT NULL,
  capture_path TEXT NOT NULL,
  capture_dir TEXT NOT NULL,
  options BLOB NOT NULL,
  idempotency_key TEXT NOT NULL,
  display_name TEXT NOT NULL,
  create_time_ms INTEGER NOT NULL,
  start_time_ms INTEGER NOT NULL DEFAULT 0,
  end_time_ms INTEGER NOT NULL DEFAULT 0,
  stage TEXT NOT NULL DEFAULT '',
  fraction REAL NOT NULL DEFAULT 0,
  frame INTEGER NOT NULL DEFAULT -1,
  message TEXT NOT NULL DEFAULT '',
  attempts INTEGER NOT NULL DEFAULT 0,
  cancel_requested INTEGER NOT NULL DEFAULT 0,
  error BLOB NOT NULL DEFAULT x'',
  result BLOB NOT NULL DEFAULT x'',
  node TEXT NOT NULL DEFAULT ''
);
CREATE UNIQUE INDEX IF NOT EXISTS jobs_idempotency
  ON jobs(tenant, idempotency_key) WHERE idempotency_key <> '';
CREATE INDEX IF NOT EXISTS jobs_tenant ON jobs(tenant, seq);
CREATE INDEX IF NOT EXISTS jobs_state ON jobs(state, seq);
CREATE TABLE IF NOT EXISTS uploads (
  id TEXT PRIMARY KEY,
  tenant TEXT NOT NULL,
  capture_dir TEXT NOT NULL,
  sha256 TEXT NOT NULL,
  size_bytes INTEGER NOT NULL,
  files INTEGER NOT NULL,
  cameras TEXT NOT NULL,
  create_time_ms INTEGER NOT NULL
);
)sql";

constexpr const char* kJobColumns =
    "id, tenant, kind, state, capture_upload_id, capture_path, capture_dir, options, "
    "idempotency_key, display_name, create_time_ms, start_time_ms, end_time_ms, stage, "
    "fraction, frame, message, attempts, cancel_requested, error, result, node, seq";

Status SqlError(sqlite3* db, const std::string& what) {
  return Internal("job store: " + what + ": " + sqlite3_errmsg(db));
}

// A prepared statement, finalized on destruction. Bind indices count from 1.
class Stmt {
 public:
  Stmt(sqlite3* db, const std::string& sql) {
    if (sqlite3_prepare_v2(db, sql.c_str(), -1, &stmt_, nullptr) != SQLITE_OK) stmt_ = nullptr;
  }
  ~Stmt() { sqlite3_finalize(stmt_); }
  Stmt(const Stmt&) = delete;
  Stmt& operator=(const Stmt&) = delete;

  bool ok() const { return stmt_ != nullptr; }
  Stmt& Bind(int i, const std::string& v) {
    sqlite3_bind_text(stmt_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT);
    return *this;
  }
  Stmt& BindBlob(int i, const std::string& v) {
    sqlite3_bind_blob(stmt_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT);
    return *this;
  }
  Stmt& Bind(int i, int64_t v) {
    sqlite3_bind_int64(stmt_, i, v);
    return *this;
  }
  Stmt& Bind(int i, double v) {
    sqlite3_bind_double(stmt_, i, v);
    return *this;
  }
  // SQLITE_ROW, SQLITE_DONE or an error code.
  int Step() { return sqlite3_step(stmt_); }
  std::string Text(int col) const {
    const auto* p = reinterpret_cast<const char*>(sqlite3_column_blob(stmt_, col));
    return p ? std::string(p, sqlite3_column_bytes(stmt_, col)) : std::string();
  }
  int64_t Int(int col) const { return sqlite3_column_int64(stmt_, col); }
  double Real(int col) const { return sqlite3_column_double(stmt_, col); }

 private:
  sqlite3_stmt* stmt_ = nullptr;
};

JobRecord ReadJob(const Stmt& s) {
  JobRecord j;
  j.id = s.Text(0);
  j.tenant = s.Text(1);
  j.kind = static_cast<PipelineKind>(s.Int(2));
  j.state = static_cast<JobState>(s.Int(3));
  j.capture_upload_id = s.Text(4);
  j.capture_path = s.Text(5);
  j.capture_dir = s.Text(6);
  j.options = s.Text(7);
  j.idempotency_key = s.Text(8);
  j.display_name = s.Text(9);
  j.create_time_ms = s.Int(10);
  j.start_time_ms = s.Int(11);
  j.end_time_ms = s.Int(12);
  j.stage = s.Text(13);
  j.fraction = s.Real(14);
  j.frame = static_cast<int>(s.Int(15));
  j.message = s.Text(16);
  j.attempts = static_cast<int>(s.Int(17));
  j.cancel_requested = s.Int(18) != 0;
  j.error = s.Text(19);
  j.result = s.Text(20);
  j.node = s.Text(21);
  return j;
}

Status Exec(sqlite3* db, const char* sql) {
  char* err = nullptr;
  if (sqlite3_exec(db, sql, nullptr, nullptr, &err) != SQLITE_OK) {
    std::string m = err ? err : "unknown error";
    sqlite3_free(err);
    return Internal(std::string("job store: ") + m);
  }
  return Status::Ok();
}

// BEGIN IMMEDIATE ... COMMIT, rolled back unless committed.
class Transaction {
 public:
  explicit Transaction(sqlite3* db) : db_(db) { began_ = Exec(db, "BEGIN IMMEDIATE").ok(); }
  ~Transaction() {
    if (began_ && !done_) (void)Exec(db_, "ROLLBACK");
  }
  bool began() const { return began_; }
  Status Commit() {
    done_ = true;
    return Exec(db_, "COMMIT");
  }

 private:
  sqlite3* db_;
  bool began_ = false;
  bool done_ = false;
};

Status JobNotFound(const std::string& id) { return NotFound("job " + id + " not found"); }

}  // namespace

SqliteJobStore::SqliteJobStore(sqlite3* db, std::filesystem::path path)
    : db_(db), path_(std::move(path)) {}

SqliteJobStore::~SqliteJobStore() { sqlite3_close(db_); }

Result<std::unique_ptr<SqliteJobStore>> SqliteJobStore::Open(const std::filesystem::path& path) {
  sqlite3* db = nullptr;
  const int flags = SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_FULLMUTEX;
  if (sqlite3_open_v2(path.c_str(), &db, flags, nullptr) != SQLITE_OK) {
    Status s = Internal(path.string() + ": cannot open the job database: " +
                        (db ? sqlite3_errmsg(db) : "out of memory"));
    sqlite3_close(db);
    return s;
  }
  std::unique_ptr<SqliteJobStore> store(new SqliteJobStore(db, path));
  sqlite3_busy_timeout(db, 5000);
  // WAL: a commit is one append to the log, readers never block the writer, and a killed process
  // loses nothing committed. synchronous=NORMAL syncs at checkpoints: durable against a crash of
  // the process (the case the service must survive), not against a power cut mid-checkpoint.
  for (const char* pragma : {"PRAGMA journal_mode=WAL", "PRAGMA synchronous=NORMAL",
                             "PRAGMA foreign_keys=ON"}) {
    Status s = Exec(db, pragma);
    if (!s.ok()) return s.WithContext(path.string());
  }
  Status s = Exec(db, kSchema);
  if (!s.ok()) return s.WithContext(path.string());
  return store;
}

Result<JobRecord> SqliteJobStore::GetLocked(const std::string& tenant, const std::string& id) {
  Stmt s(db_, std::string("SELECT ") + kJobColumns +
                  " FROM jobs WHERE id = ?1 AND (?2 = '' OR tenant = ?2)");
  if (!s.ok()) return SqlError(db_, "get");
  s.Bind(1, id).Bind(2, tenant);
  const int rc = s.Step();
  if (rc == SQLITE_ROW) return ReadJob(s);
  if (rc == SQLITE_DONE) return JobNotFound(id);
  return SqlError(db_, "get");
}

Result<std::pair<JobRecord, bool>> SqliteJobStore::Create(const JobRecord& job, int max_queued) {
  std::lock_guard<std::mutex> lock(mutex_);
  Transaction tx(db_);
  if (!tx.began()) return SqlError(db_, "begin");
  if (!job.idempotency_key.empty()) {
    Stmt s(db_, std::string("SELECT ") + kJobColumns +
                    " FROM jobs WHERE tenant = ?1 AND idempotency_key = ?2");
    if (!s.ok()) return SqlError(db_, "idempotency lookup");
    s.Bind(1, job.tenant).Bind(2, job.idempotency_key);
    if (s.Step() == SQLITE_ROW) return std::make_pair(ReadJob(s), false);
  }
  if (max_queued > 0) {
    Stmt s(db_, "SELECT COUNT(*) FROM jobs WHERE tenant = ?1 AND state = ?2");
    if (!s.ok()) return SqlError(db_, "count");
    s.Bind(1, job.tenant).Bind(2, static_cast<int64_t>(JobState::kQueued));
    if (s.Step() != SQLITE_ROW) return SqlError(db_, "count");
    if (s.Int(0) >= max_queued) {
      return Status(StatusCode::kResourceExhausted,
                    "tenant " + job.tenant + " already has " + std::to_string(s.Int(0)) +
                        " queued jobs (limit " + std::to_string(max_queued) + ")");
    }
  }
  Stmt s(db_,
         "INSERT INTO jobs (id, tenant, kind, state, capture_upload_id, capture_path, "
         "capture_dir, options, idempotency_key, display_name, create_time_ms) "
         "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11)");
  if (!s.ok()) return SqlError(db_, "insert");
  s.Bind(1, job.id)
      .Bind(2, job.tenant)
      .Bind(3, static_cast<int64_t>(job.kind))
      .Bind(4, static_cast<int64_t>(JobState::kQueued))
      .Bind(5, job.capture_upload_id)
      .Bind(6, job.capture_path)
      .Bind(7, job.capture_dir)
      .BindBlob(8, job.options)
      .Bind(9, job.idempotency_key)
      .Bind(10, job.display_name)
      .Bind(11, job.create_time_ms);
  if (s.Step() != SQLITE_DONE) return SqlError(db_, "insert job " + job.id);
  MOCAP_ASSIGN_OR_RETURN(JobRecord created, GetLocked("", job.id));
  MOCAP_RETURN_IF_ERROR(tx.Commit());
  return std::make_pair(std::move(created), true);
}

Result<JobRecord> SqliteJobStore::Get(const std::string& tenant, const std::string& id) {
  std::lock_guard<std::mutex> lock(mutex_);
  return GetLocked(tenant, id);
}

Result<JobPage> SqliteJobStore::List(const std::string& tenant, const JobFilter& filter,
                                     int page_size, const std::string& page_token) {
  int64_t before = INT64_MAX;
  if (!page_token.empty()) {
    char* end = nullptr;
    const long long v = std::strtoll(page_token.c_str(), &end, 10);
    if (end == page_token.c_str() || *end != '\0' || v <= 0) {
      return InvalidArgument("page_token: '" + page_token + "' is not a token this server gave");
    }
    before = v;
  }
  std::string sql = std::string("SELECT ") + kJobColumns +
                    " FROM jobs WHERE tenant = ?1 AND seq < ?2";
  auto in_list = [](const std::string& column, const std::vector<int64_t>& values) {
    std::string s = " AND " + column + " IN (";
    for (size_t i = 0; i < values.size(); ++i) s += (i ? "," : "") + std::to_string(values[i]);
    return s + ")";
  };
  if (!filter.states.empty()) {
    std::vector<int64_t> v;
    for (JobState st : filter.states) v.push_back(static_cast<int64_t>(st));
    sql += in_list("state", v);
  }
  if (!filter.kinds.empty()) {
    std::vector<int64_t> v;
    for (PipelineKind k : filter.kinds) v.push_back(static_cast<int64_t>(k));
    sql += in_list("kind", v);
  }
  if (!filter.idempotency_key.empty()) sql += " AND idempotency_key = ?3";
  sql += " ORDER BY seq DESC LIMIT ?4";
  std::lock_guard<std::mutex> lock(mutex_);
  Stmt s(db_, sql);
  if (!s.ok()) return SqlError(db_, "list");
  s.Bind(1, tenant).Bind(2, before).Bind(4, static_cast<int64_t>(page_size) + 1);
  if (!filter.idempotency_key.empty()) s.Bind(3, filter.idempotency_key);
  JobPage page;
  int64_t last_seq = 0;
  int rc;
  while ((rc = s.Step()) == SQLITE_ROW) {
    if (static_cast<int>(page.jobs.size()) == page_size) {
      page.next_page_token = std::to_string(last_seq);
      break;
    }
    page.jobs.push_back(ReadJob(s));
    last_seq = s.Int(22);
  }
  if (rc != SQLITE_ROW && rc != SQLITE_DONE) return SqlError(db_, "list");
  return page;
}

Result<std::optional<JobRecord>> SqliteJobStore::ClaimNext(const std::string& node) {
  std::lock_guard<std::mutex> lock(mutex_);
  Transaction tx(db_);
  if (!tx.began()) return SqlError(db_, "begin");
  std::string id;
  {
    Stmt s(db_, "SELECT id FROM jobs WHERE state = ?1 ORDER BY seq LIMIT 1");
    if (!s.ok()) return SqlError(db_, "claim");
    s.Bind(1, static_cast<int64_t>(JobState::kQueued));
    const int rc = s.Step();
    if (rc == SQLITE_DONE) return std::optional<JobRecord>();
    if (rc != SQLITE_ROW) return SqlError(db_, "claim");
    id = s.Text(0);
  }
  Stmt u(db_,
         "UPDATE jobs SET state = ?1, node = ?2, attempts = attempts + 1, start_time_ms = ?3 "
         "WHERE id = ?4 AND state = ?5");
  if (!u.ok()) return SqlError(db_, "claim");
  u.Bind(1, static_cast<int64_t>(JobState::kRunning))
      .Bind(2, node)
      .Bind(3, NowMs())
      .Bind(4, id)
      .Bind(5, static_cast<int64_t>(JobState::kQueued));
  if (u.Step() != SQLITE_DONE) return SqlError(db_, "claim " + id);
  MOCAP_ASSIGN_OR_RETURN(JobRecord job, GetLocked("", id));
  MOCAP_RETURN_IF_ERROR(tx.Commit());
  return std::optional<JobRecord>(std::move(job));
}

Result<bool> SqliteJobStore::UpdateProgress(const std::string& id,
                                            const ProgressUpdate& progress) {
  std::lock_guard<std::mutex> lock(mutex_);
  Stmt u(db_, "UPDATE jobs SET stage = ?1, fraction = ?2, frame = ?3, message = ?4 WHERE id = ?5");
  if (!u.ok()) return SqlError(db_, "progress");
  u.Bind(1, progress.stage)
      .Bind(2, progress.fraction)
      .Bind(3, static_cast<int64_t>(progress.frame))
      .Bind(4, progress.message)
      .Bind(5, id);
  if (u.Step() != SQLITE_DONE) return SqlError(db_, "progress of job " + id);
  Stmt s(db_, "SELECT cancel_requested FROM jobs WHERE id = ?1");
  if (!s.ok()) return SqlError(db_, "progress");
  s.Bind(1, id);
  if (s.Step() != SQLITE_ROW) return JobNotFound(id);
  return s.Int(0) != 0;
}

Status SqliteJobStore::Finish(const std::string& id, JobState state, const std::string& error,
                              const std::string& result) {
  if (!IsTerminal(state)) return Internal("Finish: state must be terminal");
  std::lock_guard<std::mutex> lock(mutex_);
  Stmt u(db_,
         "UPDATE jobs SET state = ?1, error = ?2, result = ?3, end_time_ms = ?4, node = '' "
         "WHERE id = ?5 AND state = ?6");
  if (!u.ok()) return SqlError(db_, "finish");
  u.Bind(1, static_cast<int64_t>(state))
      .BindBlob(2, error)
      .BindBlob(3, result)
      .Bind(4, NowMs())
      .Bind(5, id)
      .Bind(6, static_cast<int64_t>(JobState::kRunning));
  if (u.Step() != SQLITE_DONE) return SqlError(db_, "finish job " + id);
  if (sqlite3_changes(db_) != 1) return FailedPrecondition("job " + id + " is not running");
  return Status::Ok();
}

Result<JobRecord> SqliteJobStore::RequestCancel(const std::string& tenant, const std::string& id,
                                                const std::string& error) {
  std::lock_guard<std::mutex> lock(mutex_);
  Transaction tx(db_);
  if (!tx.began()) return SqlError(db_, "begin");
  MOCAP_ASSIGN_OR_RETURN(JobRecord job, GetLocked(tenant, id));
  if (job.state == JobState::kQueued || job.state == JobState::kRunning) {
    Stmt u(db_, job.state == JobState::kQueued
                    ? "UPDATE jobs SET state = ?1, end_time_ms = ?2, cancel_requested = 1, "
                      "error = ?3 WHERE id = ?4"
                    : "UPDATE jobs SET cancel_requested = 1 WHERE id = ?4");
    if (!u.ok()) return SqlError(db_, "cancel");
    if (job.state == JobState::kQueued) {
      u.Bind(1, static_cast<int64_t>(JobState::kCancelled)).Bind(2, NowMs()).BindBlob(3, error);
    }
    u.Bind(4, id);
    if (u.Step() != SQLITE_DONE) return SqlError(db_, "cancel job " + id);
    MOCAP_ASSIGN_OR_RETURN(job, GetLocked(tenant, id));
  }
  MOCAP_RETURN_IF_ERROR(tx.Commit());
  return job;
}

Status SqliteJobStore::Delete(const std::string& tenant, const std::string& id) {
  std::lock_guard<std::mutex> lock(mutex_);
  Transaction tx(db_);
  if (!tx.began()) return SqlError(db_, "begin");
  MOCAP_ASSIGN_OR_RETURN(JobRecord job, GetLocked(tenant, id));
  if (!IsTerminal(job.state)) {
    return FailedPrecondition("job " + id + " is " + JobStateName(job.state) +
                              ": cancel it before deleting it");
  }
  Stmt d(db_, "DELETE FROM jobs WHERE id = ?1");
  if (!d.ok()) return SqlError(db_, "delete");
  d.Bind(1, id);
  if (d.Step() != SQLITE_DONE) return SqlError(db_, "delete job " + id);
  return tx.Commit();
}

Result<int> SqliteJobStore::RequeueRunning(const std::string& node) {
  std::lock_guard<std::mutex> lock(mutex_);
  Stmt u(db_, "UPDATE jobs SET state = ?1, node = '' WHERE state = ?2 AND node = ?3");
  if (!u.ok()) return SqlError(db_, "requeue");
  u.Bind(1, static_cast<int64_t>(JobState::kQueued))
      .Bind(2, static_cast<int64_t>(JobState::kRunning))
      .Bind(3, node);
  if (u.Step() != SQLITE_DONE) return SqlError(db_, "requeue");
  return sqlite3_changes(db_);
}

Status SqliteJobStore::Requeue(const std::string& id) {
  std::lock_guard<std::mutex> lock(mutex_);
  Stmt u(db_, "UPDATE jobs SET state = ?1, node = '' WHERE id = ?2 AND state = ?3");
  if (!u.ok()) return SqlError(db_, "requeue");
  u.Bind(1, static_cast<int64_t>(JobState::kQueued))
      .Bind(2, id)
      .Bind(3, static_cast<int64_t>(JobState::kRunning));
  if (u.Step() != SQLITE_DONE) return SqlError(db_, "requeue job " + id);
  if (sqlite3_changes(db_) != 1) return FailedPrecondition("job " + id + " is not running");
  return Status::Ok();
}

Status SqliteJobStore::PutUpload(const UploadRecord& up) {
  std::lock_guard<std::mutex> lock(mutex_);
  Stmt s(db_,
         "INSERT INTO uploads (id, tenant, capture_dir, sha256, size_bytes, files, cameras, "
         "create_time_ms) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)");
  if (!s.ok()) return SqlError(db_, "upload");
  s.Bind(1, up.id)
      .Bind(2, up.tenant)
      .Bind(3, up.capture_dir)
      .Bind(4, up.sha256)
      .Bind(5, up.size_bytes)
      .Bind(6, static_cast<int64_t>(up.files))
      .Bind(7, up.cameras)
      .Bind(8, up.create_time_ms);
  if (s.Step() != SQLITE_DONE) return SqlError(db_, "insert upload " + up.id);
  return Status::Ok();
}

Result<UploadRecord> SqliteJobStore::GetUpload(const std::string& tenant, const std::string& id) {
  std::lock_guard<std::mutex> lock(mutex_);
  Stmt s(db_,
         "SELECT id, tenant, capture_dir, sha256, size_bytes, files, cameras, create_time_ms "
         "FROM uploads WHERE id = ?1 AND tenant = ?2");
  if (!s.ok()) return SqlError(db_, "upload");
  s.Bind(1, id).Bind(2, tenant);
  const int rc = s.Step();
  if (rc == SQLITE_DONE) return NotFound("upload " + id + " not found");
  if (rc != SQLITE_ROW) return SqlError(db_, "upload");
  UploadRecord u;
  u.id = s.Text(0);
  u.tenant = s.Text(1);
  u.capture_dir = s.Text(2);
  u.sha256 = s.Text(3);
  u.size_bytes = s.Int(4);
  u.files = static_cast<int>(s.Int(5));
  u.cameras = s.Text(6);
  u.create_time_ms = s.Int(7);
  return u;
}

}  // namespace mocap
