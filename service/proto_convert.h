// Conversions between the wire messages (mocap.v1) and the service's C++ types, and between the
// project's Status and gRPC's status with its error details. The only place that knows both.
#pragma once

#include <grpcpp/support/status.h>

#include <map>
#include <string>
#include <vector>

#include "mocap/v1/capture_service.pb.h"
#include "model/status.h"
#include "recon/pipeline/pipeline.h"
#include "service/job.h"
#include "service/limits.h"

namespace mocap {

struct FieldViolation {
  std::string field;        // e.g. "options.capture.frame_step"
  std::string description;  // what is wrong with it
};

// What an error's details say beyond its message.
struct ErrorDetails {
  std::string reason;                           // ErrorInfo.reason, default from the code
  std::map<std::string, std::string> metadata;  // ErrorInfo.metadata; filled from the message
  std::vector<FieldViolation> violations;       // BadRequest
};

grpc::StatusCode ToGrpcCode(StatusCode code);
StatusCode FromGrpcCode(grpc::StatusCode code);

// The wire form of an error: the message, an ErrorInfo (reason, and metadata naming the file,
// camera, frame or field the message names) and, with violations, a BadRequest.
v1::Status ToProtoStatus(const Status& status, const ErrorDetails& details = {});
// The same as a gRPC status whose binary details are that message.
grpc::Status ToGrpcStatus(const Status& status, const ErrorDetails& details = {});
// The project's Status of a wire error.
Status FromProtoStatus(const v1::Status& status);

// The wire kind of a pipeline kind and back; UNSPECIFIED has none.
v1::JobKind ToProtoKind(PipelineKind kind);
Result<PipelineKind> FromProtoKind(v1::JobKind kind);
v1::JobState ToProtoState(JobState state);
Result<JobState> FromProtoState(v1::JobState state);

// Checks a job's options and gives the pipeline options they mean for capture `capture_dir`
// writing into `out_dir`. Every problem found is a violation naming its field
// ("options.capture.frame_step"); the status is InvalidArgument when there are any.
Result<PipelineOptions> ToPipelineOptions(const v1::JobOptions& options, PipelineKind kind,
                                          const ServiceLimits& limits,
                                          std::vector<FieldViolation>* violations);

// The wire form of a stored job; `artifacts` lists the result (only read for succeeded jobs).
v1::Job ToProtoJob(const JobRecord& job);

// "jobs/<id>" or "<id>" -> "<id>" when it has the form of an id (16 hex digits); else empty.
std::string ParseJobId(const std::string& name);

// The capture frame a progress message is about ("frame 12 ...", "frame 12/40"), or -1.
int FrameOfMessage(const std::string& message);

}  // namespace mocap
