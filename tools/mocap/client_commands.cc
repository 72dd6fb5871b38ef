// The client commands of the capture-job service: submit, jobs, watch, fetch, cancel and batch.
// The server and token come from --server/--token or MOCAP_SERVER/MOCAP_TOKEN.
#include <CLI/CLI.hpp>

#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <iostream>
#include <unistd.h>

#include "service/client.h"
#include "tools/mocap/client_batch.h"
#include "tools/mocap/commands.h"

namespace mocap::cli {
namespace {

struct ConnectionFlags {
  std::string server;
  std::string token;
  bool tls = false;
  std::string tls_ca;
};

void AddConnectionFlags(CLI::App* cmd, ConnectionFlags* f) {
  cmd->add_option("--server", f->server, "host:port of the server (default $MOCAP_SERVER)");
  cmd->add_option("--token", f->token, "bearer token (default $MOCAP_TOKEN)");
  cmd->add_flag("--tls", f->tls, "connect with TLS");
  cmd->add_option("--tls-ca", f->tls_ca, "PEM root certificates to trust with --tls");
}

Result<std::unique_ptr<CaptureClient>> Connect(const ConnectionFlags& f) {
  ClientOptions o;
  o.address = f.server;
  o.token = f.token;
  if (o.address.empty() && std::getenv("MOCAP_SERVER")) o.address = std::getenv("MOCAP_SERVER");
  if (o.token.empty() && std::getenv("MOCAP_TOKEN")) o.token = std::getenv("MOCAP_TOKEN");
  o.tls = f.tls || !f.tls_ca.empty();
  o.tls_ca = f.tls_ca;
  return CaptureClient::Connect(o);
}

int Fail(const std::string& command, const Status& s) {
  std::cerr << "mocap " << command << ": " << s.message() << "\n";
  switch (s.code()) {
    case StatusCode::kInvalidArgument:
    case StatusCode::kNotFound:
    case StatusCode::kPermissionDenied:
    case StatusCode::kUnauthenticated:
      return 2;
    default:
      return 1;
  }
}

std::string Percent(double f) { return std::to_string(static_cast<int>(f * 100 + 0.5)) + "%"; }

// A progress line for one job: "[#####.....]  52% track frame 12".
void PrintProgress(const JobInfo& j, bool tty) {
  const int width = 30;
  const int filled = static_cast<int>(j.fraction * width + 0.5);
  std::string bar(static_cast<size_t>(std::min(width, std::max(0, filled))), '#');
  bar.resize(width, '.');
  const std::string line = std::string(JobStateName(j.state)) + " [" + bar + "] " +
                           Percent(j.fraction) + " " + j.stage + " " + j.message;
  if (tty) {
    std::fprintf(stderr, "\r\033[K%s", line.substr(0, 120).c_str());
  } else {
    std::fprintf(stderr, "%s\n", line.c_str());
  }
  std::fflush(stderr);
}

int WatchToEnd(CaptureClient& client, const std::string& id, const Context& context,
               const std::string& command) {
  const bool tty = isatty(fileno(stderr));
  std::string last_line;
  Result<JobInfo> done = client.Watch(
      id,
      [&](const JobInfo& j, const std::string&) {
        const std::string key = j.stage + Percent(j.fraction) + JobStateName(j.state);
        if (key != last_line) PrintProgress(j, tty);
        last_line = key;
      },
      context.cancel);
  if (tty) std::fprintf(stderr, "\n");
  if (!done.ok()) return Fail(command, done.status());
  if (done->state != JobState::kSucceeded) {
    std::cerr << "mocap " << command << ": job " << id << " " << JobStateName(done->state) << ": "
              << done->error.message() << "\n";
    return 1;
  }
  std::cout << "job " << id << " succeeded: " << done->artifacts.size() << " files in "
            << done->seconds << " s\n";
  return 0;
}

}  // namespace

void AddClientCommands(CLI::App& app, Context& context) {
  // submit
  {
    auto* cmd = app.add_subcommand("submit", "upload a capture (folder or archive) and queue a job");
    auto conn = std::make_shared<ConnectionFlags>();
    auto capture = std::make_shared<std::string>();
    auto kind = std::make_shared<std::string>("motion");
    auto wait = std::make_shared<bool>(false);
    auto server_path = std::make_shared<bool>(false);
    auto key = std::make_shared<std::string>();
    auto name = std::make_shared<std::string>();
    auto opts = std::make_shared<SubmitOptions>();
    auto out = std::make_shared<std::string>();
    AddConnectionFlags(cmd, conn.get());
    cmd->add_option("capture", *capture, "capture folder, .tar, .tar.gz or .zip")->required();
    cmd->add_option("--kind", *kind, "motion, body or hulls")
        ->check(CLI::IsMember({"motion", "body", "hulls"}))
        ->capture_default_str();
    cmd->add_flag("--wait", *wait, "watch the job to its end");
    cmd->add_option("--out", *out, "with --wait: fetch the result into this folder");
    cmd->add_flag("--server-path", *server_path,
                  "CAPTURE is a folder on the server (under its --capture-root): no upload");
    cmd->add_option("--idempotency-key", *key, "the same key returns the same job");
    cmd->add_option("--name", *name, "display name of the job");
    cmd->add_option("--first-frame", opts->first_frame, "first capture frame");
    cmd->add_option("--end-frame", opts->end_frame, "one past the last frame");
    cmd->add_option("--frame-step", opts->frame_step, "every n-th frame");
    cmd->add_option("--fit-frames", opts->fit_frames, "frames the shape is fitted over");
    cmd->add_option("--candidate-frames", opts->candidate_frames, "frames examined for the fit");
    cmd->add_flag("--write-hulls", opts->write_hulls, "motion: also write hulls/");
    cmd->callback([=, &context] {
      auto client = Connect(*conn);
      if (!client.ok()) return void(context.exit_code = Fail("submit", client.status()));
      SubmitRequest req;
      req.kind = *ParseJobKindFlag(*kind);
      req.options = *opts;
      req.idempotency_key = *key;
      req.display_name = name->empty() ? std::filesystem::path(*capture).filename().string() : *name;
      if (*server_path) {
        req.server_path = *capture;
      } else {
        auto up = (*client)->Upload(*capture);
        if (!up.ok()) return void(context.exit_code = Fail("submit", up.status()));
        std::cerr << "uploaded " << up->size_bytes << " bytes, " << up->files << " files, "
                  << up->cameras.size() << " cameras\n";
        req.upload_id = up->id;
      }
      auto job = (*client)->Submit(req);
      if (!job.ok()) return void(context.exit_code = Fail("submit", job.status()));
      std::cout << job->id << "\n";
      if (!*wait) return;
      context.exit_code = WatchToEnd(**client, job->id, context, "submit");
      if (context.exit_code == 0 && !out->empty()) {
        auto n = (*client)->Fetch(job->id, *out);
        if (!n.ok()) context.exit_code = Fail("submit", n.status());
      }
    });
  }
  // jobs
  {
    auto* cmd = app.add_subcommand("jobs", "list your jobs, newest first");
    auto conn = std::make_shared<ConnectionFlags>();
    auto state = std::make_shared<std::string>();
    auto limit = std::make_shared<int>(50);
    AddConnectionFlags(cmd, conn.get());
    cmd->add_option("--state", *state, "only jobs in this state")
        ->check(CLI::IsMember({"queued", "running", "succeeded", "failed", "cancelled"}));
    cmd->add_option("--limit", *limit, "at most this many")->capture_default_str();
    cmd->callback([=, &context] {
      auto client = Connect(*conn);
      if (!client.ok()) return void(context.exit_code = Fail("jobs", client.status()));
      std::vector<JobState> states;
      if (!state->empty()) states.push_back(*ParseJobState(*state));
      std::printf("%-16s  %-6s  %-9s  %-5s  %-20s  %s\n", "ID", "KIND", "STATE", "DONE", "NAME",
                  "PROGRESS / ERROR");
      std::string token;
      int shown = 0;
      do {
        auto page = (*client)->List(std::min(100, *limit - shown), token, states);
        if (!page.ok()) return void(context.exit_code = Fail("jobs", page.status()));
        for (const JobInfo& j : page->jobs) {
          const std::string detail =
              !j.error.ok() ? j.error.message() : j.stage + " " + Percent(j.fraction);
          std::printf("%-16s  %-6s  %-9s  %-5s  %-20s  %s\n", j.id.c_str(), PipelineKindName(j.kind),
                      JobStateName(j.state), j.done ? "yes" : "no",
                      j.display_name.substr(0, 20).c_str(), detail.c_str());
          ++shown;
        }
        token = page->next_page_token;
      } while (!token.empty() && shown < *limit);
    });
  }
  // watch
  {
    auto* cmd = app.add_subcommand("watch", "follow a job's progress to its end");
    auto conn = std::make_shared<ConnectionFlags>();
    auto id = std::make_shared<std::string>();
    AddConnectionFlags(cmd, conn.get());
    cmd->add_option("job", *id, "job id")->required();
    cmd->callback([=, &context] {
      auto client = Connect(*conn);
      if (!client.ok()) return void(context.exit_code = Fail("watch", client.status()));
      context.exit_code = WatchToEnd(**client, *id, context, "watch");
    });
  }
  // fetch
  {
    auto* cmd = app.add_subcommand("fetch", "download a job's result folder");
    auto conn = std::make_shared<ConnectionFlags>();
    auto id = std::make_shared<std::string>();
    auto out = std::make_shared<std::string>();
    AddConnectionFlags(cmd, conn.get());
    cmd->add_option("job", *id, "job id")->required();
    cmd->add_option("--out", *out, "folder to write the result into")->required();
    cmd->callback([=, &context] {
      auto client = Connect(*conn);
      if (!client.ok()) return void(context.exit_code = Fail("fetch", client.status()));
      auto n = (*client)->Fetch(*id, *out);
      if (!n.ok()) return void(context.exit_code = Fail("fetch", n.status()));
      std::cout << "fetched " << *n << " files into " << *out << "\n";
    });
  }
  // cancel
  {
    auto* cmd = app.add_subcommand("cancel", "cancel a queued or running job");
    auto conn = std::make_shared<ConnectionFlags>();
    auto id = std::make_shared<std::string>();
    AddConnectionFlags(cmd, conn.get());
    cmd->add_option("job", *id, "job id")->required();
    cmd->callback([=, &context] {
      auto client = Connect(*conn);
      if (!client.ok()) return void(context.exit_code = Fail("cancel", client.status()));
      auto j = (*client)->Cancel(*id);
      if (!j.ok()) return void(context.exit_code = Fail("cancel", j.status()));
      std::cout << "job " << j->id << ": " << JobStateName(j->state)
                << (j->state == JobState::kRunning ? " (stopping)" : "") << "\n";
    });
  }
  // batch
  {
    auto* cmd = app.add_subcommand(
        "batch", "submit every capture folder under ROOT once, fetch the results, summarise");
    auto conn = std::make_shared<ConnectionFlags>();
    auto o = std::make_shared<BatchOptions>();
    auto kind = std::make_shared<std::string>("motion");
    AddConnectionFlags(cmd, conn.get());
    cmd->add_option("root", o->root, "folder to search for captures (folders with intri.yml)")
        ->required();
    cmd->add_option("--kind", *kind, "motion, body or hulls")
        ->check(CLI::IsMember({"motion", "body", "hulls"}))
        ->capture_default_str();
    cmd->add_option("--out", o->out, "results under OUT/<capture's path under ROOT>; default "
                                     "next to each capture as <capture>-<kind>");
    cmd->add_option("--in-flight", o->in_flight, "jobs at once")
        ->check(CLI::Range(1, 64))
        ->capture_default_str();
    cmd->add_option("--retries", o->retries, "retries of a transient failure")
        ->check(CLI::Range(0, 20))
        ->capture_default_str();
    cmd->callback([=, &context] {
      auto client = Connect(*conn);
      if (!client.ok()) return void(context.exit_code = Fail("batch", client.status()));
      BatchOptions options = *o;
      options.kind = *ParseJobKindFlag(*kind);
      auto summary = RunBatch(**client, options, context.cancel);
      if (!summary.ok()) return void(context.exit_code = Fail("batch", summary.status()));
      PrintBatchSummary(*summary, std::cout);
      context.exit_code = summary->failed > 0 ? 1 : 0;
    });
  }
}

}  // namespace mocap::cli
