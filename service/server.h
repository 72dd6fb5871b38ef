// The capture-job server behind `mocap serve`: the CaptureService API, the standard health
// service and server reflection on one port, a job store and artifact store under the data
// folder, and the workers. gRPC stays behind the pimpl.
#pragma once

#include <chrono>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "model/status.h"
#include "service/limits.h"
#include "service/worker_pool.h"

namespace mocap {

struct ServerOptions {
  std::string listen = "127.0.0.1:50051";  // host:port; port 0 picks a free port
  std::filesystem::path data_dir;          // job store, results, uploads (required)
  // The tokens file (service/auth.h). Empty: DATA/tokens, created with one random token for the
  // tenant "default" when it does not exist.
  std::filesystem::path tokens_file;
  std::vector<std::filesystem::path> capture_roots;  // folders server-side paths may lie in
  std::filesystem::path tls_cert;  // PEM certificate chain; with tls_key: TLS, default none
  std::filesystem::path tls_key;   // PEM private key
  ServiceLimits limits;
  WorkerPoolOptions workers;  // number of workers (default 1), polling, progress interval
  // On Shutdown, running jobs get this long to finish before they are interrupted and queued
  // again to resume later; default 30 s.
  std::chrono::milliseconds drain_grace{30000};
  // The pipeline the workers run; default RunPipeline.
  PipelineFunction pipeline;

  Status Validate() const;
};

class CaptureServer {
 public:
  // Opens the stores, puts back in the queue the jobs this node was running when it last
  // stopped, starts the workers and listens.
  static Result<std::unique_ptr<CaptureServer>> Start(ServerOptions options);
  ~CaptureServer();  // Shutdown()

  int port() const;
  // "host:port" clients can dial (with the bound port).
  std::string address() const;
  // The tokens file in use.
  const std::filesystem::path& tokens_file() const;
  // Jobs put back in the queue at start (interrupted by a crash).
  int requeued_at_start() const;

  // Drains: no job starts any more, running jobs get drain_grace to finish (or are interrupted
  // and re-queued), then watchers are told and the RPCs end. Idempotent.
  void Shutdown();

  struct Impl;

 private:
  explicit CaptureServer(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace mocap
