#include "service/proto_convert.h"

#include <cctype>
#include <regex>

#include "recon/capture/capture.h"

namespace mocap {
namespace {

const char* DefaultReason(StatusCode code) {
  switch (code) {
    case StatusCode::kOk:
      return "OK";
    case StatusCode::kInvalidArgument:
      return "INVALID_INPUT";
    case StatusCode::kNotFound:
      return "NOT_FOUND";
    case StatusCode::kOutOfRange:
      return "OUT_OF_RANGE";
    case StatusCode::kFailedPrecondition:
      return "FAILED_PRECONDITION";
    case StatusCode::kDataLoss:
      return "DATA_LOSS";
    case StatusCode::kCancelled:
      return "CANCELLED";
    case StatusCode::kInternal:
      return "INTERNAL";
    case StatusCode::kUnavailable:
      return "UNAVAILABLE";
    case StatusCode::kResourceExhausted:
      return "LIMIT_EXCEEDED";
    case StatusCode::kAlreadyExists:
      return "ALREADY_EXISTS";
    case StatusCode::kPermissionDenied:
      return "PERMISSION_DENIED";
    case StatusCode::kUnauthenticated:
      return "UNAUTHENTICATED";
  }
  return "UNKNOWN";
}

// What a message names: "camera 03", "frame 12", a file name with an extension, a field path.
void FillMetadataFromMessage(const std::string& message,
                             std::map<std::string, std::string>* metadata) {
  static const std::regex camera(R"(camera '?([A-Za-z0-9_.\-]+)'?)");
  static const std::regex frame(R"(frame (\d+))");
  static const std::regex file(
      R"(([A-Za-z0-9_.\-/]+\.(yml|yaml|json|png|jpg|jpeg|mp4|avi|mkv|mov|ply|obj|glb|gltf|bvh|toml|txt|tar|gz|zip)))");
  std::smatch m;
  if (!metadata->count("camera") && std::regex_search(message, m, camera)) {
    (*metadata)["camera"] = m[1];
  }
  if (!metadata->count("frame") && std::regex_search(message, m, frame)) {
    (*metadata)["frame"] = m[1];
  }
  if (!metadata->count("file") && std::regex_search(message, m, file)) {
    (*metadata)["file"] = m[1];
  }
}

MaskSource FromProtoMasks(v1::MaskSource m) {
  switch (m) {
    case v1::MASK_SOURCE_MASKS:
      return MaskSource::kMasks;
    case v1::MASK_SOURCE_IMAGES:
      return MaskSource::kImages;
    default:
      return MaskSource::kAuto;
  }
}

google::protobuf::Timestamp ToTimestamp(int64_t ms) {
  google::protobuf::Timestamp t;
  t.set_seconds(ms / 1000);
  t.set_nanos(static_cast<int32_t>((ms % 1000) * 1000000));
  return t;
}

}  // namespace

grpc::StatusCode ToGrpcCode(StatusCode code) {
  switch (code) {
    case StatusCode::kOk:
      return grpc::StatusCode::OK;
    case StatusCode::kInvalidArgument:
      return grpc::StatusCode::INVALID_ARGUMENT;
    case StatusCode::kNotFound:
      return grpc::StatusCode::NOT_FOUND;
    case StatusCode::kOutOfRange:
      return grpc::StatusCode::OUT_OF_RANGE;
    case StatusCode::kFailedPrecondition:
      return grpc::StatusCode::FAILED_PRECONDITION;
    case StatusCode::kDataLoss:
      return grpc::StatusCode::DATA_LOSS;
    case StatusCode::kCancelled:
      return grpc::StatusCode::CANCELLED;
    case StatusCode::kInternal:
      return grpc::StatusCode::INTERNAL;
    case StatusCode::kUnavailable:
      return grpc::StatusCode::UNAVAILABLE;
    case StatusCode::kResourceExhausted:
      return grpc::StatusCode::RESOURCE_EXHAUSTED;
    case StatusCode::kAlreadyExists:
      return grpc::StatusCode::ALREADY_EXISTS;
    case StatusCode::kPermissionDenied:
      return grpc::StatusCode::PERMISSION_DENIED;
    case StatusCode::kUnauthenticated:
      return grpc::StatusCode::UNAUTHENTICATED;
  }
  return grpc::StatusCode::UNKNOWN;
}

StatusCode FromGrpcCode(grpc::StatusCode code) {
  switch (code) {
    case grpc::StatusCode::OK:
      return StatusCode::kOk;
    case grpc::StatusCode::INVALID_ARGUMENT:
      return StatusCode::kInvalidArgument;
    case grpc::StatusCode::NOT_FOUND:
      return StatusCode::kNotFound;
    case grpc::StatusCode::OUT_OF_RANGE:
      return StatusCode::kOutOfRange;
    case grpc::StatusCode::FAILED_PRECONDITION:
      return StatusCode::kFailedPrecondition;
    case grpc::StatusCode::DATA_LOSS:
      return StatusCode::kDataLoss;
    case grpc::StatusCode::CANCELLED:
      return StatusCode::kCancelled;
    case grpc::StatusCode::UNAVAILABLE:
    case grpc::StatusCode::DEADLINE_EXCEEDED:
      return StatusCode::kUnavailable;
    case grpc::StatusCode::RESOURCE_EXHAUSTED:
      return StatusCode::kResourceExhausted;
    case grpc::StatusCode::ALREADY_EXISTS:
      return StatusCode::kAlreadyExists;
    case grpc::StatusCode::PERMISSION_DENIED:
      return StatusCode::kPermissionDenied;
    case grpc::StatusCode::UNAUTHENTICATED:
      return StatusCode::kUnauthenticated;
    default:
      return StatusCode::kInternal;
  }
}

v1::Status ToProtoStatus(const Status& status, const ErrorDetails& details) {
  v1::Status out;
  out.set_code(static_cast<int>(ToGrpcCode(status.code())));
  out.set_message(status.message());
  v1::ErrorInfo info;
  info.set_reason(details.reason.empty() ? DefaultReason(status.code()) : details.reason);
  info.set_domain("mocap");
  std::map<std::string, std::string> metadata = details.metadata;
  FillMetadataFromMessage(status.message(), &metadata);
  for (const auto& [k, v] : metadata) (*info.mutable_metadata())[k] = v;
  out.add_details()->PackFrom(info);
  if (!details.violations.empty()) {
    v1::BadRequest bad;
    for (const FieldViolation& v : details.violations) {
      auto* fv = bad.add_field_violations();
      fv->set_field(v.field);
      fv->set_description(v.description);
    }
    out.add_details()->PackFrom(bad);
  }
  return out;
}

grpc::Status ToGrpcStatus(const Status& status, const ErrorDetails& details) {
  if (status.ok()) return grpc::Status::OK;
  return grpc::Status(ToGrpcCode(status.code()), status.message(),
                      ToProtoStatus(status, details).SerializeAsString());
}

Status FromProtoStatus(const v1::Status& status) {
  const StatusCode code = FromGrpcCode(static_cast<grpc::StatusCode>(status.code()));
  if (code == StatusCode::kOk) return Status::Ok();
  return Status(code, status.message());
}

v1::JobKind ToProtoKind(PipelineKind kind) {
  switch (kind) {
    case PipelineKind::kHulls:
      return v1::HULLS;
    case PipelineKind::kBodyModel:
      return v1::BODY_MODEL;
    case PipelineKind::kMotion:
      return v1::MOTION;
  }
  return v1::JOB_KIND_UNSPECIFIED;
}

Result<PipelineKind> FromProtoKind(v1::JobKind kind) {
  switch (kind) {
    case v1::HULLS:
      return PipelineKind::kHulls;
    case v1::BODY_MODEL:
      return PipelineKind::kBodyModel;
    case v1::MOTION:
      return PipelineKind::kMotion;
    default:
      return InvalidArgument("kind: must be HULLS, BODY_MODEL or MOTION");
  }
}

v1::JobState ToProtoState(JobState state) { return static_cast<v1::JobState>(state); }

Result<JobState> FromProtoState(v1::JobState state) {
  if (state >= v1::QUEUED && state <= v1::CANCELLED) return static_cast<JobState>(state);
  return InvalidArgument("states: unknown job state " + std::to_string(state));
}

Result<PipelineOptions> ToPipelineOptions(const v1::JobOptions& o, PipelineKind kind,
                                          const ServiceLimits& limits,
                                          std::vector<FieldViolation>* violations) {
  PipelineOptions p;
  p.kind = kind;
  std::vector<FieldViolation> found;
  auto violate = [&found](const std::string& field, const std::string& what) {
    found.push_back({field, what});
  };
  // Capture selection.
  const v1::CaptureSelection& c = o.capture();
  if (c.has_first_frame()) p.capture.first_frame = c.first_frame();
  if (c.has_end_frame()) p.capture.end_frame = c.end_frame();
  if (c.has_frame_step()) p.capture.frame_step = c.frame_step();
  for (const std::string& cam : c.cameras()) p.capture.cameras.push_back(cam);
  if (c.has_first_frame() && c.first_frame() < 0) {
    violate("options.capture.first_frame", "must be >= 0");
  }
  if (c.has_end_frame() && c.end_frame() < 1) violate("options.capture.end_frame", "must be >= 1");
  if (c.has_frame_step() && c.frame_step() < 1) {
    violate("options.capture.frame_step", "must be >= 1");
  }
  if (c.has_first_frame() && c.has_end_frame() && c.end_frame() <= c.first_frame()) {
    violate("options.capture.end_frame", "must be greater than first_frame");
  }
  if (c.has_first_frame() && c.has_end_frame() &&
      static_cast<int64_t>(c.end_frame()) - c.first_frame() > limits.max_frames) {
    violate("options.capture.end_frame",
            "the selection spans more than " + std::to_string(limits.max_frames) + " frames");
  }
  for (int i = 0; i < c.cameras_size(); ++i) {
    if (c.cameras(i).empty()) {
      violate("options.capture.cameras[" + std::to_string(i) + "]", "empty camera name");
    }
  }
  if (found.empty()) {
    Status s = p.capture.Validate();
    if (!s.ok()) violate("options.capture", s.message());
  }
  // Hulls.
  const v1::HullOptions& h = o.hulls();
  if (h.has_voxel_size()) p.hulls.hull.voxel_size = h.voxel_size();
  if (h.has_tolerance()) p.hulls.hull.tolerance = h.tolerance();
  if (h.has_min_views()) p.hulls.hull.min_views = h.min_views();
  if (h.has_target_edge_length()) p.hulls.hull.surface.target_edge_length = h.target_edge_length();
  p.hulls.masks_from = FromProtoMasks(h.masks_from());
  if (h.has_voxel_size() && !(h.voxel_size() >= 0.001 && h.voxel_size() <= 0.5)) {
    violate("options.hulls.voxel_size", "must be in [0.001, 0.5] m");
  }
  if (h.has_tolerance() && h.tolerance() < 0) violate("options.hulls.tolerance", "must be >= 0");
  if (h.has_min_views() && h.min_views() < 0) violate("options.hulls.min_views", "must be >= 0");
  if (h.has_target_edge_length() && !(h.target_edge_length() >= 0)) {
    violate("options.hulls.target_edge_length", "must be >= 0");
  }
  // Fit.
  const v1::FitOptions& f = o.fit();
  if (f.has_fit_frames()) p.fit.fit_frames = f.fit_frames();
  if (f.has_candidate_frames()) p.fit.candidate_frames = f.candidate_frames();
  if (f.has_personalise()) p.fit.personalise = f.personalise();
  if (f.has_write_overlays()) p.fit.write_overlays = f.write_overlays();
  if (f.has_voxel_size()) p.fit.hull.voxel_size = f.voxel_size();
  p.fit.masks_from = FromProtoMasks(f.masks_from());
  if (f.has_fit_frames() && f.fit_frames() < 1) violate("options.fit.fit_frames", "must be >= 1");
  if (f.has_candidate_frames() && p.fit.candidate_frames < p.fit.fit_frames) {
    violate("options.fit.candidate_frames", "must be >= fit_frames");
  }
  if (f.has_voxel_size() && !(f.voxel_size() >= 0.001 && f.voxel_size() <= 0.5)) {
    violate("options.fit.voxel_size", "must be in [0.001, 0.5] m");
  }
  // Track.
  const v1::TrackOptions& t = o.track();
  if (t.has_key_frame_interval()) p.track.key_frame_interval = t.key_frame_interval();
  if (t.has_floor_contacts()) p.track.floor_contacts = t.floor_contacts();
  if (t.has_voxel_size()) p.track.hull.voxel_size = t.voxel_size();
  if (t.has_threads()) p.track.threads = t.threads();
  p.track.masks_from = FromProtoMasks(t.masks_from());
  if (t.has_key_frame_interval() && (t.key_frame_interval() < 0 || t.key_frame_interval() == 1)) {
    violate("options.track.key_frame_interval", "must be 0 or >= 2");
  }
  if (t.has_voxel_size() && !(t.voxel_size() >= 0.001 && t.voxel_size() <= 0.5)) {
    violate("options.track.voxel_size", "must be in [0.001, 0.5] m");
  }
  if (t.has_threads() && (t.threads() < 0 || t.threads() > 256)) {
    violate("options.track.threads", "must be in [0, 256]");
  }
  p.write_hulls = o.write_hulls();
  // The stages' own checks, for what the wire checks above do not cover.
  if (found.empty()) {
    if (kind == PipelineKind::kHulls || p.write_hulls) {
      Status s = p.hulls.Validate();
      if (!s.ok()) violate("options.hulls", s.message());
    }
    if (kind != PipelineKind::kHulls) {
      Status s = p.fit.Validate();
      if (!s.ok()) violate("options.fit", s.message());
    }
  }
  if (violations != nullptr) *violations = found;
  if (!found.empty()) {
    std::string m = found.front().field + ": " + found.front().description;
    if (found.size() > 1) m += " (and " + std::to_string(found.size() - 1) + " more)";
    return InvalidArgument(m);
  }
  return p;
}

v1::Job ToProtoJob(const JobRecord& job) {
  v1::Job out;
  out.set_name("jobs/" + job.id);
  out.set_id(job.id);
  out.set_kind(ToProtoKind(job.kind));
  out.set_state(ToProtoState(job.state));
  out.set_done(IsTerminal(job.state));
  if (!job.capture_upload_id.empty()) {
    out.mutable_capture()->set_upload_id(job.capture_upload_id);
  } else {
    out.mutable_capture()->set_server_path(job.capture_path);
  }
  out.mutable_options()->ParseFromString(job.options);
  out.set_idempotency_key(job.idempotency_key);
  out.set_display_name(job.display_name);
  *out.mutable_create_time() = ToTimestamp(job.create_time_ms);
  if (job.start_time_ms > 0) *out.mutable_start_time() = ToTimestamp(job.start_time_ms);
  if (job.end_time_ms > 0) *out.mutable_end_time() = ToTimestamp(job.end_time_ms);
  auto* progress = out.mutable_progress();
  progress->set_stage(job.stage);
  progress->set_fraction(job.fraction);
  progress->set_frame(job.frame);
  progress->set_message(job.message);
  out.set_attempts(job.attempts);
  out.set_cancel_requested(job.cancel_requested);
  if (job.state == JobState::kFailed || job.state == JobState::kCancelled) {
    v1::Status* error = out.mutable_error();
    if (job.error.empty() || !error->ParseFromString(job.error)) {
      *error = ToProtoStatus(job.state == JobState::kCancelled
                                 ? Cancelled("job " + job.id + " was cancelled")
                                 : Internal("job " + job.id + " failed"));
    }
  } else if (job.state == JobState::kSucceeded) {
    out.mutable_result()->ParseFromString(job.result);
  }
  return out;
}

std::string ParseJobId(const std::string& name) {
  std::string id = name;
  if (id.compare(0, 5, "jobs/") == 0) id = id.substr(5);
  if (id.size() != 16) return "";
  for (char c : id) {
    if (!std::isxdigit(static_cast<unsigned char>(c)) || std::isupper(static_cast<unsigned char>(c))) {
      return "";
    }
  }
  return id;
}

int FrameOfMessage(const std::string& message) {
  static const std::regex frame(R"(\bframe (\d+))");
  std::smatch m;
  if (std::regex_search(message, m, frame)) {
    try {
      return std::stoi(m[1]);
    } catch (...) {
      return -1;
    }
  }
  return -1;
}

}  // namespace mocap
