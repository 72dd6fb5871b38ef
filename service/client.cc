#include "service/client.h"

#include <grpcpp/grpcpp.h>
#include <unistd.h>

#include <fstream>
#include <sstream>
#include <thread>

#include "mocap/v1/capture_service.grpc.pb.h"
#include "service/archive_pack.h"
#include "service/proto_convert.h"
#include "service/sha256.h"

namespace fs = std::filesystem;

namespace mocap {
namespace {

constexpr size_t kUploadChunk = 1 << 20;

Status FromGrpc(const grpc::Status& s, const std::string& what) {
  if (s.ok()) return Status::Ok();
  std::string message = s.error_message();
  // The details' BadRequest names the fields; add them when the message does not.
  v1::Status details;
  if (!s.error_details().empty() && details.ParseFromString(s.error_details())) {
    for (const auto& any : details.details()) {
      v1::BadRequest bad;
      if (any.UnpackTo(&bad)) {
        for (const auto& v : bad.field_violations()) {
          if (message.find(v.field()) == std::string::npos) {
            message += " [" + v.field() + ": " + v.description() + "]";
          }
        }
      }
    }
  }
  return Status(FromGrpcCode(s.error_code()), what + ": " + message);
}

int64_t Millis(const google::protobuf::Timestamp& t) {
  return t.seconds() * 1000 + t.nanos() / 1000000;
}

JobInfo ToInfo(const v1::Job& j) {
  JobInfo info;
  info.id = j.id();
  if (auto k = FromProtoKind(j.kind()); k.ok()) info.kind = *k;
  if (auto s = FromProtoState(j.state()); s.ok()) info.state = *s;
  info.done = j.done();
  info.display_name = j.display_name();
  info.idempotency_key = j.idempotency_key();
  info.stage = j.progress().stage();
  info.fraction = j.progress().fraction();
  info.frame = j.progress().frame();
  info.message = j.progress().message();
  info.attempts = j.attempts();
  if (j.has_error()) info.error = FromProtoStatus(j.error());
  if (j.has_result()) {
    for (const auto& a : j.result().artifacts()) info.artifacts.push_back({a.path(), a.size_bytes()});
    for (const auto& s : j.result().stages_resumed()) info.stages_resumed.push_back(s);
    info.frames = j.result().frames();
    info.seconds = j.result().seconds();
  }
  info.create_time_ms = Millis(j.create_time());
  info.start_time_ms = Millis(j.start_time());
  info.end_time_ms = Millis(j.end_time());
  return info;
}

}  // namespace

struct CaptureClient::Impl {
  ClientOptions options;
  std::shared_ptr<grpc::Channel> channel;
  std::unique_ptr<v1::CaptureService::Stub> stub;

  void Prepare(grpc::ClientContext* ctx, bool deadline) const {
    ctx->AddMetadata("authorization", "Bearer " + options.token);
    if (deadline) ctx->set_deadline(std::chrono::system_clock::now() + options.timeout);
  }
};

Status ClientOptions::Validate() const {
  if (address.empty()) return InvalidArgument("--server (or MOCAP_SERVER): required");
  if (token.empty()) return InvalidArgument("--token (or MOCAP_TOKEN): required");
  if (timeout.count() <= 0) return InvalidArgument("timeout must be > 0");
  return Status::Ok();
}

Result<PipelineKind> ParseJobKindFlag(const std::string& name) {
  auto kind = ParsePipelineKind(name);
  if (!kind.ok()) return kind.status().WithContext("--kind");
  return kind;
}

CaptureClient::CaptureClient(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
CaptureClient::~CaptureClient() = default;

Result<std::unique_ptr<CaptureClient>> CaptureClient::Connect(const ClientOptions& options) {
  MOCAP_RETURN_IF_ERROR(options.Validate());
  auto impl = std::make_unique<Impl>();
  impl->options = options;
  std::shared_ptr<grpc::ChannelCredentials> creds = grpc::InsecureChannelCredentials();
  if (options.tls) {
    grpc::SslCredentialsOptions ssl;
    if (!options.tls_ca.empty()) {
      std::ifstream in(options.tls_ca);
      if (!in) return NotFound("--tls-ca " + options.tls_ca.string() + ": cannot open");
      std::stringstream ss;
      ss << in.rdbuf();
      ssl.pem_root_certs = ss.str();
    }
    creds = grpc::SslCredentials(ssl);
  }
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(8 << 20);
  impl->channel = grpc::CreateCustomChannel(options.address, creds, args);
  impl->stub = v1::CaptureService::NewStub(impl->channel);
  return std::unique_ptr<CaptureClient>(new CaptureClient(std::move(impl)));
}

Result<UploadInfo> CaptureClient::Upload(const fs::path& capture,
                                         const std::function<void(int64_t, int64_t)>& progress) {
  fs::path archive = capture;
  fs::path packed;
  v1::ArchiveFormat format = v1::ARCHIVE_FORMAT_UNSPECIFIED;
  if (fs::is_directory(capture)) {
    packed = fs::temp_directory_path() /
             ("mocap-upload-" + std::to_string(::getpid()) + "-" + NewId() + ".tar.gz");
    Result<int64_t> files = PackFolder(capture, packed);
    if (!files.ok()) return files.status();
    archive = packed;
    format = v1::TAR_GZ;
  } else if (!fs::is_regular_file(capture)) {
    return NotFound(capture.string() + ": no such capture folder or archive");
  }
  struct Cleanup {
    fs::path p;
    ~Cleanup() {
      std::error_code ec;
      if (!p.empty()) fs::remove(p, ec);
    }
  } cleanup{packed};
  MOCAP_ASSIGN_OR_RETURN(const std::string sha, Sha256File(archive));
  const int64_t size = static_cast<int64_t>(fs::file_size(archive));
  grpc::ClientContext ctx;
  impl_->Prepare(&ctx, false);
  v1::Upload resp;
  auto writer = impl_->stub->UploadCapture(&ctx, &resp);
  v1::UploadCaptureRequest msg;
  auto* header = msg.mutable_header();
  header->set_file_name(capture.filename().string() + (packed.empty() ? "" : ".tar.gz"));
  header->set_format(format);
  header->set_size_bytes(size);
  header->set_sha256(sha);
  bool open = writer->Write(msg);
  std::ifstream in(archive, std::ios::binary);
  std::string buf(kUploadChunk, '\0');
  int64_t sent = 0;
  while (open && in) {
    in.read(buf.data(), static_cast<std::streamsize>(buf.size()));
    const auto n = in.gcount();
    if (n <= 0) break;
    msg.Clear();
    msg.set_chunk(buf.data(), static_cast<size_t>(n));
    open = writer->Write(msg);
    sent += n;
    if (progress) progress(sent, size);
  }
  writer->WritesDone();
  MOCAP_RETURN_IF_ERROR(FromGrpc(writer->Finish(), "upload " + capture.string()));
  UploadInfo info;
  info.id = resp.id();
  info.size_bytes = resp.size_bytes();
  info.files = resp.files();
  for (const auto& c : resp.cameras()) info.cameras.push_back(c);
  return info;
}

Result<JobInfo> CaptureClient::Submit(const SubmitRequest& r) {
  v1::SubmitJobRequest req;
  if (!r.upload_id.empty()) req.mutable_capture()->set_upload_id(r.upload_id);
  if (!r.server_path.empty()) req.mutable_capture()->set_server_path(r.server_path);
  req.set_kind(ToProtoKind(r.kind));
  req.set_idempotency_key(r.idempotency_key);
  req.set_display_name(r.display_name);
  v1::JobOptions* o = req.mutable_options();
  const SubmitOptions& s = r.options;
  if (s.first_frame) o->mutable_capture()->set_first_frame(*s.first_frame);
  if (s.end_frame) o->mutable_capture()->set_end_frame(*s.end_frame);
  if (s.frame_step) o->mutable_capture()->set_frame_step(*s.frame_step);
  for (const std::string& c : s.cameras) o->mutable_capture()->add_cameras(c);
  if (s.fit_frames) o->mutable_fit()->set_fit_frames(*s.fit_frames);
  if (s.candidate_frames) o->mutable_fit()->set_candidate_frames(*s.candidate_frames);
  if (s.write_overlays) o->mutable_fit()->set_write_overlays(*s.write_overlays);
  if (s.hull_voxel) o->mutable_hulls()->set_voxel_size(*s.hull_voxel);
  o->set_write_hulls(s.write_hulls);
  grpc::ClientContext ctx;
  impl_->Prepare(&ctx, true);
  v1::Job job;
  MOCAP_RETURN_IF_ERROR(FromGrpc(impl_->stub->SubmitJob(&ctx, req, &job), "submit"));
  return ToInfo(job);
}

Result<JobInfo> CaptureClient::Get(const std::string& id) {
  v1::GetJobRequest req;
  req.set_id(id);
  grpc::ClientContext ctx;
  impl_->Prepare(&ctx, true);
  v1::Job job;
  MOCAP_RETURN_IF_ERROR(FromGrpc(impl_->stub->GetJob(&ctx, req, &job), "job " + id));
  return ToInfo(job);
}

Result<JobListing> CaptureClient::List(int page_size, const std::string& page_token,
                                       const std::vector<JobState>& states,
                                       const std::string& idempotency_key) {
  v1::ListJobsRequest req;
  req.set_page_size(page_size);
  req.set_page_token(page_token);
  for (JobState s : states) req.add_states(ToProtoState(s));
  req.set_idempotency_key(idempotency_key);
  grpc::ClientContext ctx;
  impl_->Prepare(&ctx, true);
  v1::ListJobsResponse resp;
  MOCAP_RETURN_IF_ERROR(FromGrpc(impl_->stub->ListJobs(&ctx, req, &resp), "list jobs"));
  JobListing out;
  for (const auto& j : resp.jobs()) out.jobs.push_back(ToInfo(j));
  out.next_page_token = resp.next_page_token();
  return out;
}

Result<JobInfo> CaptureClient::Cancel(const std::string& id) {
  v1::CancelJobRequest req;
  req.set_id(id);
  grpc::ClientContext ctx;
  impl_->Prepare(&ctx, true);
  v1::Job job;
  MOCAP_RETURN_IF_ERROR(FromGrpc(impl_->stub->CancelJob(&ctx, req, &job), "cancel " + id));
  return ToInfo(job);
}

Status CaptureClient::Delete(const std::string& id) {
  v1::DeleteJobRequest req;
  req.set_id(id);
  grpc::ClientContext ctx;
  impl_->Prepare(&ctx, true);
  v1::DeleteJobResponse resp;
  return FromGrpc(impl_->stub->DeleteJob(&ctx, req, &resp), "delete " + id);
}

Result<JobInfo> CaptureClient::Watch(
    const std::string& id, const std::function<void(const JobInfo&, const std::string&)>& on_event,
    const std::atomic<bool>* cancel) {
  grpc::ClientContext ctx;
  impl_->Prepare(&ctx, false);
  v1::WatchJobRequest req;
  req.set_id(id);
  std::atomic<bool> finished{false};
  // Ctrl-C ends the stream from another thread: a blocked Read returns then.
  std::thread stopper;
  if (cancel != nullptr) {
    stopper = std::thread([&] {
      while (!finished.load()) {
        if (cancel->load()) {
          ctx.TryCancel();
          return;
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
      }
    });
  }
  auto reader = impl_->stub->WatchJob(&ctx, req);
  v1::JobEvent event;
  std::optional<JobInfo> last;
  while (reader->Read(&event)) {
    last = ToInfo(event.job());
    if (on_event) on_event(*last, event.log());
  }
  const grpc::Status s = reader->Finish();
  finished.store(true);
  if (stopper.joinable()) stopper.join();
  if (cancel != nullptr && cancel->load()) return Cancelled("watch " + id + ": interrupted");
  MOCAP_RETURN_IF_ERROR(FromGrpc(s, "watch " + id));
  if (!last) return Internal("watch " + id + ": the stream ended without an event");
  if (!last->done) return Status(StatusCode::kUnavailable, "watch " + id + ": stream ended early");
  return *last;
}

Status CaptureClient::Download(const std::string& id, const std::string& path,
                               const fs::path& dest) {
  std::error_code ec;
  fs::create_directories(dest.parent_path(), ec);
  const fs::path part = dest.string() + ".part";
  int64_t offset = fs::exists(part) ? static_cast<int64_t>(fs::file_size(part)) : 0;
  for (int attempt = 0; attempt < 2; ++attempt) {
    grpc::ClientContext ctx;
    impl_->Prepare(&ctx, false);
    v1::DownloadArtifactRequest req;
    req.set_job_id(id);
    req.set_path(path);
    req.set_offset(offset);
    auto reader = impl_->stub->DownloadArtifact(&ctx, req);
    std::ofstream out(part, offset > 0 ? std::ios::binary | std::ios::app
                                       : std::ios::binary | std::ios::trunc);
    if (!out) return Internal(part.string() + ": cannot write");
    v1::ArtifactChunk chunk;
    std::string sha;
    while (reader->Read(&chunk)) {
      out.write(chunk.data().data(), static_cast<std::streamsize>(chunk.data().size()));
      if (!chunk.sha256().empty()) sha = chunk.sha256();
    }
    out.close();
    const grpc::Status s = reader->Finish();
    if (s.error_code() == grpc::StatusCode::OUT_OF_RANGE && offset > 0) {
      offset = 0;  // the .part is longer than the file: start again
      continue;
    }
    MOCAP_RETURN_IF_ERROR(FromGrpc(s, "download " + path + " of job " + id));
    MOCAP_ASSIGN_OR_RETURN(const std::string got, Sha256File(part));
    if (got != sha) {
      fs::remove(part, ec);
      return DataLoss("download " + path + " of job " + id + ": checksum mismatch");
    }
    fs::rename(part, dest, ec);
    if (ec) return Internal(dest.string() + ": " + ec.message());
    return Status::Ok();
  }
  return DataLoss("download " + path + " of job " + id + ": could not resume");
}

Result<int> CaptureClient::Fetch(const std::string& id, const fs::path& out_dir) {
  MOCAP_ASSIGN_OR_RETURN(JobInfo job, Get(id));
  if (job.state != JobState::kSucceeded) {
    MOCAP_RETURN_IF_ERROR(Download(id, "job.log", out_dir / "job.log"));
    return FailedPrecondition("job " + id + " is " + JobStateName(job.state) +
                              (job.error.ok() ? "" : ": " + job.error.message()) +
                              " (its log is in " + (out_dir / "job.log").string() + ")");
  }
  int fetched = 0;
  for (const ArtifactFile& a : job.artifacts) {
    const fs::path dest = out_dir / fs::path(a.path).lexically_normal();
    // A result path never leaves out_dir: the server's paths are relative and have no "..".
    if (a.path.empty() || fs::path(a.path).is_absolute() || a.path.find("..") != std::string::npos) {
      return DataLoss("job " + id + ": the server sent an unsafe artifact path '" + a.path + "'");
    }
    std::error_code ec;
    if (fs::is_regular_file(dest) && static_cast<int64_t>(fs::file_size(dest, ec)) == a.size_bytes) {
      continue;
    }
    MOCAP_RETURN_IF_ERROR(Download(id, a.path, dest));
    ++fetched;
  }
  MOCAP_RETURN_IF_ERROR(Download(id, "job.log", out_dir / "job.log"));
  return fetched;
}

}  // namespace mocap
