#include "service/server.h"

#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/grpcpp.h>
#include <grpcpp/health_check_service_interface.h>
#include <sys/stat.h>

#include <fstream>
#include <mutex>
#include <sstream>

#include "mocap/v1/capture_service.grpc.pb.h"
#include "recon/capture/capture.h"
#include "service/archive_extract.h"
#include "service/artifact_store.h"
#include "service/auth.h"
#include "service/capture_roots.h"
#include "service/job_events.h"
#include "service/proto_convert.h"
#include "service/service_log.h"
#include "service/sha256.h"
#include "service/sqlite_job_store.h"

namespace fs = std::filesystem;

namespace mocap {
namespace {

constexpr int64_t kChunkBytes = 1 << 20;         // download chunk
constexpr int kMaxMessageBytes = 8 << 20;        // an upload chunk is at most 4 MiB
constexpr auto kWatchPoll = std::chrono::milliseconds(1000);  // store re-read while watching

Result<std::string> ReadText(const fs::path& path, const std::string& what) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return NotFound(what + " " + path.string() + ": cannot open");
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

bool Printable(const std::string& s) {
  for (unsigned char c : s) {
    if (c < ' ' || c > '~') return false;
  }
  return true;
}

grpc::Status Error(const Status& s, const std::string& reason = "",
                   std::map<std::string, std::string> metadata = {},
                   std::vector<FieldViolation> violations = {}) {
  return ToGrpcStatus(s, {reason, std::move(metadata), std::move(violations)});
}

grpc::Status BadField(const std::string& field, const std::string& what) {
  return Error(InvalidArgument(field + ": " + what), "INVALID_FIELD", {}, {{field, what}});
}

ArchiveFormat FromProtoFormat(v1::ArchiveFormat f) {
  switch (f) {
    case v1::TAR:
      return ArchiveFormat::kTar;
    case v1::TAR_GZ:
      return ArchiveFormat::kTarGz;
    case v1::ZIP:
      return ArchiveFormat::kZip;
    default:
      return ArchiveFormat::kAuto;
  }
}

std::string Join(const std::vector<std::string>& v) {
  std::string s;
  for (size_t i = 0; i < v.size(); ++i) s += (i ? "," : "") + v[i];
  return s;
}

}  // namespace

Status ServerOptions::Validate() const {
  if (listen.empty()) return InvalidArgument("--listen: empty");
  if (data_dir.empty()) return InvalidArgument("--data-dir: required");
  if (tls_cert.empty() != tls_key.empty()) {
    return InvalidArgument("--tls-cert and --tls-key go together");
  }
  if (drain_grace.count() < 0) return InvalidArgument("drain grace must be >= 0");
  return workers.Validate();
}

// The API. Synchronous handlers: each call holds one thread of gRPC's pool, and the long ones
// (WatchJob, UploadCapture, DownloadArtifact) only wait on the network, a condition variable or
// the disk; the computing happens on the workers. This keeps every handler a straight-line
// function that is easy to check.
class CaptureServiceImpl final : public v1::CaptureService::Service {
 public:
  CaptureServiceImpl(CaptureServer::Impl* server) : server_(server) {}

  grpc::Status SubmitJob(grpc::ServerContext* ctx, const v1::SubmitJobRequest* req,
                         v1::Job* resp) override;
  grpc::Status GetJob(grpc::ServerContext* ctx, const v1::GetJobRequest* req,
                      v1::Job* resp) override;
  grpc::Status ListJobs(grpc::ServerContext* ctx, const v1::ListJobsRequest* req,
                        v1::ListJobsResponse* resp) override;
  grpc::Status CancelJob(grpc::ServerContext* ctx, const v1::CancelJobRequest* req,
                         v1::Job* resp) override;
  grpc::Status DeleteJob(grpc::ServerContext* ctx, const v1::DeleteJobRequest* req,
                         v1::DeleteJobResponse* resp) override;
  grpc::Status WatchJob(grpc::ServerContext* ctx, const v1::WatchJobRequest* req,
                        grpc::ServerWriter<v1::JobEvent>* writer) override;
  grpc::Status UploadCapture(grpc::ServerContext* ctx,
                             grpc::ServerReader<v1::UploadCaptureRequest>* reader,
                             v1::Upload* resp) override;
  grpc::Status DownloadArtifact(grpc::ServerContext* ctx, const v1::DownloadArtifactRequest* req,
                                grpc::ServerWriter<v1::ArtifactChunk>* writer) override;

 private:
  Result<std::string> Authenticate(grpc::ServerContext* ctx) const;
  grpc::Status ReceiveUpload(grpc::ServerContext* ctx,
                             grpc::ServerReader<v1::UploadCaptureRequest>* reader,
                             const std::string& tenant, const std::string& id, v1::Upload* resp);

  CaptureServer::Impl* server_;
};

struct CaptureServer::Impl {
  ServerOptions options;
  std::optional<ArtifactStore> artifacts;
  std::unique_ptr<JobStore> store;
  std::optional<TokenTable> tokens;
  std::optional<CaptureRoots> roots;
  fs::path tokens_file;
  std::string node;
  int requeued = 0;
  JobEvents events;
  std::unique_ptr<WorkerPool> workers;
  std::unique_ptr<CaptureServiceImpl> service;
  std::unique_ptr<grpc::Server> server;
  int port = 0;
  std::mutex shutdown_mutex;
  bool shut_down = false;  // guarded by shutdown_mutex
};

Result<std::string> CaptureServiceImpl::Authenticate(grpc::ServerContext* ctx) const {
  const auto& md = ctx->client_metadata();
  auto it = md.find("authorization");
  const std::string value = it == md.end() ? "" : std::string(it->second.data(), it->second.size());
  return server_->tokens->Authenticate(value);
}

#define MOCAP_AUTHENTICATE(tenant_var)                    \
  Result<std::string> tenant_var##_result = Authenticate(ctx); \
  if (!tenant_var##_result.ok()) return Error(tenant_var##_result.status()); \
  const std::string tenant_var = *tenant_var##_result

grpc::Status CaptureServiceImpl::SubmitJob(grpc::ServerContext* ctx,
                                           const v1::SubmitJobRequest* req, v1::Job* resp) {
  MOCAP_AUTHENTICATE(tenant);
  const ServiceLimits& limits = server_->options.limits;
  if (static_cast<int>(req->idempotency_key().size()) > limits.max_idempotency_key ||
      !Printable(req->idempotency_key())) {
    return BadField("idempotency_key", "at most " + std::to_string(limits.max_idempotency_key) +
                                           " printable ASCII characters");
  }
  if (static_cast<int>(req->display_name().size()) > limits.max_display_name) {
    return BadField("display_name",
                    "at most " + std::to_string(limits.max_display_name) + " characters");
  }
  // The same key returns the existing job, whatever the rest of the request says.
  if (!req->idempotency_key().empty()) {
    JobFilter filter;
    filter.idempotency_key = req->idempotency_key();
    Result<JobPage> page = server_->store->List(tenant, filter, 1, "");
    if (!page.ok()) return Error(page.status());
    if (!page->jobs.empty()) {
      *resp = ToProtoJob(page->jobs.front());
      return grpc::Status::OK;
    }
  }
  Result<PipelineKind> kind = FromProtoKind(req->kind());
  if (!kind.ok()) return BadField("kind", "must be HULLS, BODY_MODEL or MOTION");

  JobRecord job;
  job.tenant = tenant;
  job.kind = *kind;
  switch (req->capture().source_case()) {
    case v1::CaptureSource::kUploadId: {
      Result<UploadRecord> up = server_->store->GetUpload(tenant, req->capture().upload_id());
      if (!up.ok()) {
        return Error(NotFound("capture.upload_id: upload " + req->capture().upload_id() +
                              " not found"),
                     "UPLOAD_NOT_FOUND");
      }
      job.capture_upload_id = up->id;
      job.capture_dir = up->capture_dir;
      break;
    }
    case v1::CaptureSource::kServerPath: {
      Result<fs::path> dir = server_->roots->Resolve(req->capture().server_path());
      if (!dir.ok()) {
        return Error(dir.status(), dir.status().code() == StatusCode::kPermissionDenied
                                       ? "PATH_OUTSIDE_CAPTURE_ROOTS"
                                       : "",
                     {{"path", req->capture().server_path()}});
      }
      job.capture_path = req->capture().server_path();
      job.capture_dir = dir->string();
      break;
    }
    default:
      return BadField("capture", "give an upload_id or a server_path");
  }

  std::vector<FieldViolation> violations;
  Result<PipelineOptions> options =
      ToPipelineOptions(req->options(), job.kind, limits, &violations);
  if (!options.ok()) return Error(options.status(), "INVALID_OPTIONS", {}, violations);
  // The capture is checked now, so that a broken one is refused with a message naming its file
  // and camera instead of becoming a job that fails later. Capture::Open reads the calibration
  // and each camera's first frame only.
  Result<Capture> capture = Capture::Open(job.capture_dir, options->capture);
  if (!capture.ok()) {
    return Error(InvalidArgument("capture: " + capture.status().message()), "CAPTURE_INVALID");
  }
  if (capture->num_frames() > limits.max_frames) {
    return Error(Status(StatusCode::kResourceExhausted,
                        "capture: " + std::to_string(capture->num_frames()) +
                            " frames selected, more than the limit of " +
                            std::to_string(limits.max_frames)),
                 "TOO_MANY_FRAMES", {{"limit", std::to_string(limits.max_frames)}});
  }
  job.id = NewId();
  job.options = req->options().SerializeAsString();
  job.idempotency_key = req->idempotency_key();
  job.display_name = req->display_name();
  job.create_time_ms = NowMs();
  Result<std::pair<JobRecord, bool>> created = server_->store->Create(job, limits.max_queued_jobs);
  if (!created.ok()) {
    return Error(created.status(),
                 created.status().code() == StatusCode::kResourceExhausted ? "TOO_MANY_QUEUED_JOBS"
                                                                           : "",
                 {{"limit", std::to_string(limits.max_queued_jobs)}});
  }
  if (created->second) {
    ServiceLog("job " + created->first.id + " (" + tenant + "): queued");
    server_->workers->Wake();
  }
  *resp = ToProtoJob(created->first);
  return grpc::Status::OK;
}

grpc::Status CaptureServiceImpl::GetJob(grpc::ServerContext* ctx, const v1::GetJobRequest* req,
                                        v1::Job* resp) {
  MOCAP_AUTHENTICATE(tenant);
  const std::string id = ParseJobId(req->id());
  if (id.empty()) return Error(NotFound("job " + req->id() + " not found"));
  Result<JobRecord> job = server_->store->Get(tenant, id);
  if (!job.ok()) return Error(job.status());
  *resp = ToProtoJob(*job);
  return grpc::Status::OK;
}

grpc::Status CaptureServiceImpl::ListJobs(grpc::ServerContext* ctx,
                                          const v1::ListJobsRequest* req,
                                          v1::ListJobsResponse* resp) {
  MOCAP_AUTHENTICATE(tenant);
  if (req->page_size() < 0) return BadField("page_size", "must be >= 0");
  const int page_size = req->page_size() == 0
                            ? 50
                            : std::min(req->page_size(), server_->options.limits.max_page_size);
  JobFilter filter;
  for (int s : req->states()) {
    Result<JobState> state = FromProtoState(static_cast<v1::JobState>(s));
    if (!state.ok()) return BadField("states", state.status().message());
    filter.states.push_back(*state);
  }
  for (int k : req->kinds()) {
    Result<PipelineKind> kind = FromProtoKind(static_cast<v1::JobKind>(k));
    if (!kind.ok()) return BadField("kinds", "unknown job kind " + std::to_string(k));
    filter.kinds.push_back(*kind);
  }
  filter.idempotency_key = req->idempotency_key();
  Result<JobPage> page = server_->store->List(tenant, filter, page_size, req->page_token());
  if (!page.ok()) {
    return Error(page.status(), "", {},
                 page.status().code() == StatusCode::kInvalidArgument
                     ? std::vector<FieldViolation>{{"page_token", page.status().message()}}
                     : std::vector<FieldViolation>{});
  }
  for (const JobRecord& j : page->jobs) *resp->add_jobs() = ToProtoJob(j);
  resp->set_next_page_token(page->next_page_token);
  return grpc::Status::OK;
}

grpc::Status CaptureServiceImpl::CancelJob(grpc::ServerContext* ctx,
                                           const v1::CancelJobRequest* req, v1::Job* resp) {
  MOCAP_AUTHENTICATE(tenant);
  const std::string id = ParseJobId(req->id());
  if (id.empty()) return Error(NotFound("job " + req->id() + " not found"));
  const std::string error =
      ToProtoStatus(Cancelled("job " + id + " was cancelled before it started"))
          .SerializeAsString();
  Result<JobRecord> job = server_->store->RequestCancel(tenant, id, error);
  if (!job.ok()) return Error(job.status());
  if (job->state == JobState::kRunning) server_->workers->Cancel(id);
  if (job->state == JobState::kCancelled) server_->events.Publish({*job, ""});
  *resp = ToProtoJob(*job);
  return grpc::Status::OK;
}

grpc::Status CaptureServiceImpl::DeleteJob(grpc::ServerContext* ctx,
                                           const v1::DeleteJobRequest* req,
                                           v1::DeleteJobResponse*) {
  MOCAP_AUTHENTICATE(tenant);
  const std::string id = ParseJobId(req->id());
  if (id.empty()) return Error(NotFound("job " + req->id() + " not found"));
  Status s = server_->store->Delete(tenant, id);
  if (!s.ok()) return Error(s);
  s = server_->artifacts->RemoveJob(id);
  if (!s.ok()) ServiceLog("job " + id + ": deleted, but " + s.ToString());
  return grpc::Status::OK;
}

grpc::Status CaptureServiceImpl::WatchJob(grpc::ServerContext* ctx,
                                          const v1::WatchJobRequest* req,
                                          grpc::ServerWriter<v1::JobEvent>* writer) {
  MOCAP_AUTHENTICATE(tenant);
  const std::string id = ParseJobId(req->id());
  if (id.empty()) return Error(NotFound("job " + req->id() + " not found"));
  // Subscribe before reading the current state, so that no event falls between the two.
  std::shared_ptr<JobEvents::Subscription> sub = server_->events.Subscribe(id);
  Result<JobRecord> job = server_->store->Get(tenant, id);
  if (!job.ok()) return Error(job.status());
  auto send = [writer](const JobRecord& j, const std::string& log) {
    v1::JobEvent e;
    *e.mutable_job() = ToProtoJob(j);
    *e.mutable_progress() = e.job().progress();
    e.set_log(log);
    return writer->Write(e);
  };
  if (!send(*job, "")) return grpc::Status::OK;
  JobState last_state = job->state;
  std::string last_message = job->message;
  while (!IsTerminal(last_state)) {
    if (ctx->IsCancelled()) return grpc::Status::CANCELLED;
    std::optional<JobEvent> event = sub->Next(kWatchPoll);
    if (!event) {
      if (sub->closed()) {
        return Error(Status(StatusCode::kUnavailable,
                            "the server is shutting down; watch job " + id + " again later"));
      }
      // No event for a while: the job may run on another node sharing the store.
      Result<JobRecord> now = server_->store->Get(tenant, id);
      if (!now.ok()) return Error(now.status());
      if (now->state == last_state && now->message == last_message) continue;
      event = JobEvent{*now, ""};
    }
    last_state = event->job.state;
    last_message = event->job.message;
    if (!send(event->job, event->log)) return grpc::Status::OK;
  }
  return grpc::Status::OK;
}

grpc::Status CaptureServiceImpl::UploadCapture(
    grpc::ServerContext* ctx, grpc::ServerReader<v1::UploadCaptureRequest>* reader,
    v1::Upload* resp) {
  MOCAP_AUTHENTICATE(tenant);
  const std::string id = NewId();
  grpc::Status s = ReceiveUpload(ctx, reader, tenant, id, resp);
  if (!s.ok()) {
    std::error_code ec;
    fs::remove_all(server_->artifacts->UploadDir(id), ec);
  }
  return s;
}

grpc::Status CaptureServiceImpl::ReceiveUpload(
    grpc::ServerContext* ctx, grpc::ServerReader<v1::UploadCaptureRequest>* reader,
    const std::string& tenant, const std::string& id, v1::Upload* resp) {
  const ServiceLimits& limits = server_->options.limits;
  v1::UploadCaptureRequest msg;
  if (!reader->Read(&msg) || msg.part_case() != v1::UploadCaptureRequest::kHeader) {
    return BadField("header", "the first message of an upload must be its header");
  }
  const v1::UploadHeader header = msg.header();
  const std::string name = header.file_name().empty() ? "upload" : header.file_name();
  if (header.size_bytes() <= 0) return BadField("header.size_bytes", "must be > 0");
  if (header.size_bytes() > limits.max_upload_bytes) {
    return Error(Status(StatusCode::kResourceExhausted,
                        name + ": " + std::to_string(header.size_bytes()) +
                            " bytes, more than the upload limit of " +
                            std::to_string(limits.max_upload_bytes)),
                 "UPLOAD_TOO_LARGE", {{"limit", std::to_string(limits.max_upload_bytes)}});
  }
  const std::string& want_sha = header.sha256();
  bool hex = want_sha.size() == 64;
  for (char c : want_sha) hex = hex && std::isxdigit(static_cast<unsigned char>(c));
  if (!hex) return BadField("header.sha256", "must be 64 hex digits");

  const fs::path dir = server_->artifacts->UploadDir(id);
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) return Error(Internal(dir.string() + ": " + ec.message()));
  const fs::path part = dir / "archive.part";
  std::ofstream out(part, std::ios::binary);
  if (!out) return Error(Internal(part.string() + ": cannot create"));
  Sha256 sha;
  int64_t received = 0;
  while (reader->Read(&msg)) {
    if (msg.part_case() != v1::UploadCaptureRequest::kChunk) {
      return BadField("header", "an upload has one header, in its first message");
    }
    const std::string& chunk = msg.chunk();
    received += static_cast<int64_t>(chunk.size());
    if (received > header.size_bytes()) {
      return Error(InvalidArgument(name + ": more bytes than the " +
                                   std::to_string(header.size_bytes()) + " its header declares"),
                   "UPLOAD_SIZE_MISMATCH");
    }
    sha.Update(chunk);
    out.write(chunk.data(), static_cast<std::streamsize>(chunk.size()));
  }
  out.close();
  if (ctx->IsCancelled()) return Error(Cancelled(name + ": the upload was abandoned"));
  if (!out) return Error(Internal(part.string() + ": write failed"));
  if (received != header.size_bytes()) {
    return Error(DataLoss(name + ": truncated upload: " + std::to_string(received) + " of " +
                          std::to_string(header.size_bytes()) + " bytes arrived"),
                 "UPLOAD_TRUNCATED");
  }
  const std::string got_sha = sha.HexDigest();
  std::string want_lower = want_sha;
  for (char& c : want_lower) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  if (got_sha != want_lower) {
    return Error(DataLoss(name + ": checksum mismatch: the bytes received have SHA-256 " +
                          got_sha + ", the header says " + want_lower),
                 "UPLOAD_CHECKSUM_MISMATCH");
  }
  // Extraction is disk work bounded by the limits, on this call's own thread.
  const fs::path files = dir / "files";
  fs::create_directories(files, ec);
  ExtractOptions extract;
  extract.format = FromProtoFormat(header.format());
  extract.max_bytes = limits.max_extracted_bytes;
  extract.max_entries = limits.max_archive_entries;
  extract.name = name;
  Result<ExtractSummary> summary = ExtractArchive(part, files, extract);
  fs::remove(part, ec);  // the extracted folder is what jobs read
  if (!summary.ok()) {
    return Error(summary.status(), summary.status().code() == StatusCode::kPermissionDenied
                                       ? "ARCHIVE_ENTRY_UNSAFE"
                                       : "ARCHIVE_INVALID");
  }
  Result<fs::path> capture_dir = FindCaptureFolder(files, name);
  if (!capture_dir.ok()) return Error(capture_dir.status(), "CAPTURE_INVALID");
  Result<Capture> capture = Capture::Open(*capture_dir);
  if (!capture.ok()) {
    return Error(InvalidArgument(name + ": " + capture.status().message()), "CAPTURE_INVALID");
  }
  UploadRecord up;
  up.id = id;
  up.tenant = tenant;
  up.capture_dir = capture_dir->string();
  up.sha256 = got_sha;
  up.size_bytes = received;
  up.files = summary->files;
  up.cameras = Join(capture->camera_names());
  up.create_time_ms = NowMs();
  Status stored = server_->store->PutUpload(up);
  if (!stored.ok()) return Error(stored);
  resp->set_id(id);
  resp->set_size_bytes(received);
  resp->set_sha256(got_sha);
  resp->set_files(summary->files);
  for (const std::string& c : capture->camera_names()) resp->add_cameras(c);
  ServiceLog("upload " + id + " (" + tenant + "): " + name + ", " + std::to_string(received) +
             " bytes, " + std::to_string(summary->files) + " files");
  return grpc::Status::OK;
}

grpc::Status CaptureServiceImpl::DownloadArtifact(grpc::ServerContext* ctx,
                                                  const v1::DownloadArtifactRequest* req,
                                                  grpc::ServerWriter<v1::ArtifactChunk>* writer) {
  MOCAP_AUTHENTICATE(tenant);
  const std::string id = ParseJobId(req->job_id());
  if (id.empty()) return Error(NotFound("job " + req->job_id() + " not found"));
  Result<JobRecord> job = server_->store->Get(tenant, id);
  if (!job.ok()) return Error(job.status());
  if (req->path() != "job.log" && !IsTerminal(job->state)) {
    return Error(FailedPrecondition("job " + id + " is " + JobStateName(job->state) +
                                    ": its result folder is not final yet (job.log is)"));
  }
  Result<fs::path> path = server_->artifacts->ResolveDownload(id, req->path());
  if (!path.ok()) {
    return Error(path.status(), "", {{"path", req->path()}},
                 path.status().code() == StatusCode::kInvalidArgument
                     ? std::vector<FieldViolation>{{"path", path.status().message()}}
                     : std::vector<FieldViolation>{});
  }
  std::ifstream in(*path, std::ios::binary);
  if (!in) return Error(NotFound("path: " + req->path() + ": cannot open"));
  in.seekg(0, std::ios::end);
  const int64_t size = static_cast<int64_t>(in.tellg());
  in.seekg(0);
  if (req->offset() < 0 || req->offset() > size) {
    return Error(OutOfRange("offset: " + std::to_string(req->offset()) + " is outside [0, " +
                            std::to_string(size) + "] of " + req->path()),
                 "", {}, {{"offset", "outside the file"}});
  }
  // The digest covers the whole file, so the bytes before the offset are read too.
  Sha256 sha;
  std::string buf(static_cast<size_t>(kChunkBytes), '\0');
  int64_t pos = 0;
  while (pos < req->offset()) {
    const int64_t n = std::min<int64_t>(kChunkBytes, req->offset() - pos);
    in.read(buf.data(), n);
    sha.Update(buf.data(), static_cast<size_t>(n));
    pos += n;
  }
  do {
    if (ctx->IsCancelled()) return grpc::Status::CANCELLED;
    const int64_t n = std::min<int64_t>(kChunkBytes, size - pos);
    in.read(buf.data(), n);
    if (in.gcount() != n) return Error(DataLoss(req->path() + ": short read"));
    sha.Update(buf.data(), static_cast<size_t>(n));
    v1::ArtifactChunk chunk;
    chunk.set_offset(pos);
    chunk.set_data(buf.data(), static_cast<size_t>(n));
    chunk.set_size_bytes(size);
    pos += n;
    if (pos == size) chunk.set_sha256(sha.HexDigest());
    if (!writer->Write(chunk)) return grpc::Status::OK;
  } while (pos < size);
  return grpc::Status::OK;
}

CaptureServer::CaptureServer(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}

CaptureServer::~CaptureServer() { Shutdown(); }

int CaptureServer::port() const { return impl_->port; }

std::string CaptureServer::address() const {
  const std::string& listen = impl_->options.listen;
  std::string host = listen.substr(0, listen.rfind(':'));
  if (host == "0.0.0.0" || host == "[::]" || host.empty()) host = "127.0.0.1";
  return host + ":" + std::to_string(impl_->port);
}

const fs::path& CaptureServer::tokens_file() const { return impl_->tokens_file; }
int CaptureServer::requeued_at_start() const { return impl_->requeued; }

Result<std::unique_ptr<CaptureServer>> CaptureServer::Start(ServerOptions options) {
  MOCAP_RETURN_IF_ERROR(options.Validate());
  auto impl = std::make_unique<Impl>();
  if (!options.pipeline) options.pipeline = [](const PipelineOptions& o, const Progress& p) {
    return RunPipeline(o, p);
  };
  impl->options = options;
  MOCAP_ASSIGN_OR_RETURN(ArtifactStore artifacts, ArtifactStore::Open(options.data_dir));
  impl->artifacts = std::move(artifacts);
  MOCAP_ASSIGN_OR_RETURN(impl->node, impl->artifacts->NodeId());
  MOCAP_ASSIGN_OR_RETURN(std::unique_ptr<SqliteJobStore> store,
                         SqliteJobStore::Open(impl->artifacts->data_dir() / "jobs.db"));
  impl->store = std::move(store);

  impl->tokens_file = options.tokens_file;
  if (impl->tokens_file.empty()) {
    impl->tokens_file = impl->artifacts->data_dir() / "tokens";
    if (!fs::exists(impl->tokens_file)) {
      const std::string token = NewId() + NewId() + NewId() + NewId();
      MOCAP_RETURN_IF_ERROR(WriteFileAtomically(
          impl->tokens_file, "# <token> <tenant>, one a line\n" + token + " default\n"));
      ::chmod(impl->tokens_file.c_str(), 0600);
      ServiceLog("created " + impl->tokens_file.string() + " with a token for tenant 'default'");
    }
  }
  MOCAP_ASSIGN_OR_RETURN(TokenTable tokens, TokenTable::Read(impl->tokens_file));
  impl->tokens = std::move(tokens);
  MOCAP_ASSIGN_OR_RETURN(CaptureRoots roots, CaptureRoots::Create(options.capture_roots));
  impl->roots = std::move(roots);

  // The jobs this node was running when it stopped: they run again, resuming finished stages.
  MOCAP_ASSIGN_OR_RETURN(impl->requeued, impl->store->RequeueRunning(impl->node));
  if (impl->requeued > 0) {
    ServiceLog(std::to_string(impl->requeued) + " interrupted job(s) queued again");
  }

  std::shared_ptr<grpc::ServerCredentials> creds = grpc::InsecureServerCredentials();
  if (!options.tls_cert.empty()) {
    MOCAP_ASSIGN_OR_RETURN(std::string cert, ReadText(options.tls_cert, "--tls-cert"));
    MOCAP_ASSIGN_OR_RETURN(std::string key, ReadText(options.tls_key, "--tls-key"));
    grpc::SslServerCredentialsOptions ssl;
    ssl.pem_key_cert_pairs.push_back({key, cert});
    creds = grpc::SslServerCredentials(ssl);
  }
  impl->service = std::make_unique<CaptureServiceImpl>(impl.get());
  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  builder.AddListeningPort(options.listen, creds, &impl->port);
  builder.RegisterService(impl->service.get());
  builder.SetMaxReceiveMessageSize(kMaxMessageBytes);
  impl->server = builder.BuildAndStart();
  if (!impl->server || impl->port == 0) {
    return Status(StatusCode::kUnavailable, "--listen " + options.listen + ": cannot listen");
  }
  impl->server->GetHealthCheckService()->SetServingStatus("mocap.v1.CaptureService", true);
  impl->workers = std::make_unique<WorkerPool>(impl->store.get(), &*impl->artifacts,
                                               &impl->events, options.pipeline, impl->node,
                                               options.workers);
  impl->workers->Start();
  ServiceLog("listening on " + options.listen.substr(0, options.listen.rfind(':')) + ":" +
             std::to_string(impl->port) + (options.tls_cert.empty() ? "" : " (TLS)") + ", " +
             std::to_string(options.workers.workers) + " worker(s), data " +
             impl->artifacts->data_dir().string());
  return std::unique_ptr<CaptureServer>(new CaptureServer(std::move(impl)));
}

void CaptureServer::Shutdown() {
  std::lock_guard<std::mutex> lock(impl_->shutdown_mutex);
  if (impl_->shut_down) return;
  impl_->shut_down = true;
  ServiceLog("draining: no job starts any more");
  impl_->server->GetHealthCheckService()->SetServingStatus("mocap.v1.CaptureService", false);
  impl_->workers->Drain(impl_->options.drain_grace);
  impl_->events.Close();
  impl_->server->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(5));
  impl_->server->Wait();
  ServiceLog("stopped");
}

}  // namespace mocap
