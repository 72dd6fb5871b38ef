// `mocap serve`: the capture-job server (service/server.h) until SIGTERM or Ctrl-C, then a drain.
#include <CLI/CLI.hpp>

#include <chrono>
#include <fstream>
#include <iostream>
#include <thread>

#include "service/artifact_store.h"
#include "service/server.h"
#include "tools/mocap/commands.h"

namespace mocap::cli {

void AddServeCommand(CLI::App& app, Context& context) {
  auto* cmd = app.add_subcommand("serve", "run the capture-job server (gRPC)");
  auto o = std::make_shared<ServerOptions>();
  auto roots = std::make_shared<std::vector<std::string>>();
  auto data = std::make_shared<std::string>();
  auto tokens = std::make_shared<std::string>();
  auto cert = std::make_shared<std::string>();
  auto key = std::make_shared<std::string>();
  auto port_file = std::make_shared<std::string>();
  auto max_upload_mb = std::make_shared<int64_t>(o->limits.max_upload_bytes >> 20);
  auto drain_s = std::make_shared<double>(30.0);
  cmd->add_option("--listen", o->listen, "host:port to listen on (port 0: any free port)")
      ->capture_default_str();
  cmd->add_option("--data-dir", *data, "folder of the job database, results and uploads")
      ->required();
  cmd->add_option("--workers", o->workers.workers, "jobs run at once")
      ->check(CLI::Range(0, 64))
      ->capture_default_str();
  cmd->add_option("--tokens", *tokens,
                  "tokens file: '<token> <tenant>' per line; default DATA/tokens (created with "
                  "one token for tenant 'default')");
  cmd->add_option("--tls-cert", *cert, "PEM certificate chain: serve TLS");
  cmd->add_option("--tls-key", *key, "PEM private key of --tls-cert");
  cmd->add_option("--capture-root", *roots,
                  "folder that server-side capture paths may lie under (repeatable)");
  cmd->add_option("--max-upload-mb", *max_upload_mb, "largest upload (MiB)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--max-queued", o->limits.max_queued_jobs, "queued jobs per tenant, 0 = any")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_option("--drain-seconds", *drain_s,
                  "on SIGTERM, how long running jobs may take to finish before they are "
                  "interrupted and queued again")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_option("--port-file", *port_file, "write the bound port to this file");
  cmd->callback([=, &context] {
    ServerOptions options = *o;
    options.data_dir = *data;
    options.tokens_file = *tokens;
    options.tls_cert = *cert;
    options.tls_key = *key;
    for (const std::string& r : *roots) options.capture_roots.emplace_back(r);
    options.limits.max_upload_bytes = *max_upload_mb << 20;
    options.drain_grace = std::chrono::milliseconds(static_cast<int64_t>(*drain_s * 1000));
    Result<std::unique_ptr<CaptureServer>> server = CaptureServer::Start(options);
    if (!server.ok()) {
      std::cerr << "mocap serve: " << server.status().message() << "\n";
      context.exit_code = 2;
      return;
    }
    std::cout << "mocap serve: listening on " << (*server)->address() << ", tokens in "
              << (*server)->tokens_file().string() << std::endl;
    if (!port_file->empty()) {
      Status s = WriteFileAtomically(*port_file, std::to_string((*server)->port()) + "\n");
      if (!s.ok()) std::cerr << "mocap serve: " << s.message() << "\n";
    }
    // The signal handler only sets the flag; the drain runs here, outside it.
    while (!context.cancel->load()) std::this_thread::sleep_for(std::chrono::milliseconds(100));
    (*server)->Shutdown();
    context.exit_code = 0;
  });
}

}  // namespace mocap::cli
