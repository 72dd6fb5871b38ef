// The server in-process on a loopback port with a small pipeline of the test's own (it writes
// artifacts through temporary names, reports progress and honours cancellation), and clients:
// the project's CaptureClient and raw stubs for requests the client never sends.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <thread>

#include "mocap/v1/capture_service.grpc.pb.h"
#include "recon/export/atomic_file.h"
#include "recon/synth/synth_capture.h"
#include "service/client.h"
#include "service/server.h"
#include "service/sha256.h"
#include "tests/support/test_data.h"

namespace fs = std::filesystem;

namespace mocap {
namespace {

constexpr const char* kAlice = "alice-token-0123456789";
constexpr const char* kBob = "bob-token-0123456789ab";

// Frames of `steps` units, each `step_ms` long; fails at `fail_at` when the capture's first
// frame option says so (first_frame == 1 is the test's marker of a job that fails mid-way).
Result<PipelineReport> FakePipeline(const PipelineOptions& o, const Progress& p, int steps,
                                    int step_ms) {
  for (int i = 0; i < steps; ++i) {
    if (p.Cancelled()) return Cancelled("stopped at frame " + std::to_string(i));
    p.Report("work", static_cast<double>(i) / steps, "frame " + std::to_string(i));
    if (o.capture.first_frame == 1 && i == steps / 2) {
      return InvalidArgument("camera 01: frame " + std::to_string(i) + ": images/01/000001.jpg "
                             "is unreadable");
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(step_ms));
  }
  MOCAP_RETURN_IF_ERROR(WriteFileAtomically(o.out_dir / "result.txt",
                                            "kind " + std::to_string(static_cast<int>(o.kind))));
  p.Report("work", 1.0, "done");
  PipelineReport r;
  r.kind = o.kind;
  r.stages_run = {"work"};
  r.artifacts = {"result.txt"};
  r.frames = steps;
  return r;
}

class ServerTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    capture_ = new fs::path(testing::ScratchDir("server_capture") / "cap");
    SynthOptions s;
    s.out_dir = *capture_;
    s.num_frames = 2;
    s.rig.num_cameras = 4;
    s.rig.width = s.rig.height = 128;
    s.rig.focal_length_px = 55;
    s.write_truth_meshes = false;
    auto r = WriteSyntheticCapture(s);
    ASSERT_TRUE(r.ok()) << r.status().ToString();
  }
  static void TearDownTestSuite() { delete capture_; }

  void StartServer(const std::string& name, int steps = 10, int step_ms = 20,
                   ServiceLimits limits = {}, int workers = 2, bool fresh = true) {
    if (fresh) data_ = testing::ScratchDir("server_" + name);
    std::ofstream(data_ / "tokens.txt") << kAlice << " alice\n" << kBob << " bob\n";
    ServerOptions o;
    o.listen = "127.0.0.1:0";
    o.data_dir = data_ / "data";
    o.tokens_file = data_ / "tokens.txt";
    o.capture_roots = {capture_->parent_path()};
    o.limits = limits;
    o.workers.workers = workers;
    o.workers.poll = std::chrono::milliseconds(50);
    o.drain_grace = std::chrono::milliseconds(0);
    o.pipeline = [steps, step_ms](const PipelineOptions& po, const Progress& p) {
      return FakePipeline(po, p, steps, step_ms);
    };
    auto server = CaptureServer::Start(o);
    ASSERT_TRUE(server.ok()) << server.status().ToString();
    server_ = std::move(*server);
  }

  std::unique_ptr<CaptureClient> Client(const std::string& token = kAlice) {
    ClientOptions o;
    o.address = server_->address();
    o.token = token;
    auto client = CaptureClient::Connect(o);
    return std::move(client).value();
  }

  SubmitRequest PathRequest(PipelineKind kind = PipelineKind::kHulls) {
    SubmitRequest r;
    r.server_path = capture_->string();
    r.kind = kind;
    return r;
  }

  static fs::path* capture_;
  fs::path data_;
  std::unique_ptr<CaptureServer> server_;
};

fs::path* ServerTest::capture_ = nullptr;

TEST_F(ServerTest, SubmitWatchFetch) {
  StartServer("basic");
  auto client = Client();
  auto job = client->Submit(PathRequest());
  ASSERT_TRUE(job.ok()) << job.status().ToString();
  EXPECT_EQ(job->state, JobState::kQueued);
  int events = 0;
  double last_fraction = -1;
  bool monotone = true;
  auto done = client->Watch(job->id, [&](const JobInfo& j, const std::string&) {
    ++events;
    if (j.state == JobState::kRunning && j.stage == "work") {
      monotone = monotone && j.fraction >= last_fraction;
      last_fraction = j.fraction;
    }
  });
  ASSERT_TRUE(done.ok()) << done.status().ToString();
  EXPECT_EQ(done->state, JobState::kSucceeded);
  EXPECT_GE(events, 5) << "progress events arrive while it runs";
  EXPECT_TRUE(monotone);
  ASSERT_EQ(done->artifacts.size(), 1u);
  EXPECT_EQ(done->artifacts[0].path, "result.txt");
  const fs::path out = data_ / "fetched";
  auto n = client->Fetch(job->id, out);
  ASSERT_TRUE(n.ok()) << n.status().ToString();
  std::ifstream in(out / "result.txt");
  std::string text((std::istreambuf_iterator<char>(in)), {});
  EXPECT_EQ(text, "kind 0");
  EXPECT_TRUE(fs::is_regular_file(out / "job.log"));
  // A late watcher gets the final state at once.
  auto late = client->Watch(job->id, {});
  ASSERT_TRUE(late.ok());
  EXPECT_EQ(late->state, JobState::kSucceeded);
  // Idempotency through the API.
  SubmitRequest keyed = PathRequest();
  keyed.idempotency_key = "walk-01";
  auto k1 = client->Submit(keyed);
  auto k2 = client->Submit(keyed);
  ASSERT_TRUE(k1.ok() && k2.ok());
  EXPECT_EQ(k1->id, k2->id);
}

TEST_F(ServerTest, TokensAndTenants) {
  StartServer("tenants");
  auto alice = Client(kAlice);
  auto job = alice->Submit(PathRequest());
  ASSERT_TRUE(job.ok());
  auto bob = Client(kBob);
  EXPECT_EQ(bob->Get(job->id).status().code(), StatusCode::kNotFound);
  EXPECT_EQ(bob->Cancel(job->id).status().code(), StatusCode::kNotFound);
  EXPECT_EQ(bob->Delete(job->id).code(), StatusCode::kNotFound);
  EXPECT_EQ(bob->Watch(job->id, {}).status().code(), StatusCode::kNotFound);
  EXPECT_EQ(bob->Download(job->id, "job.log", data_ / "x").code(), StatusCode::kNotFound);
  EXPECT_TRUE(bob->List(10, "")->jobs.empty());
  auto stranger = Client("not-a-known-token-000");
  EXPECT_EQ(stranger->List(10, "").status().code(), StatusCode::kUnauthenticated);
  EXPECT_EQ(stranger->Submit(PathRequest()).status().code(), StatusCode::kUnauthenticated);
  // No metadata at all, through a raw stub.
  auto channel = grpc::CreateChannel(server_->address(), grpc::InsecureChannelCredentials());
  auto stub = v1::CaptureService::NewStub(channel);
  grpc::ClientContext ctx;
  v1::ListJobsResponse resp;
  EXPECT_EQ(stub->ListJobs(&ctx, {}, &resp).error_code(), grpc::StatusCode::UNAUTHENTICATED);
}

TEST_F(ServerTest, BadRequestsAnswerWithTheFieldAtFault) {
  ServiceLimits limits;
  limits.max_queued_jobs = 2;
  StartServer("bad", 10, 20, limits, /*workers=*/0);
  auto client = Client();
  SubmitRequest outside = PathRequest();
  outside.server_path = "/etc";
  EXPECT_EQ(client->Submit(outside).status().code(), StatusCode::kPermissionDenied);
  SubmitRequest dots = PathRequest();
  dots.server_path = (capture_->parent_path() / ".." / "..").string();
  EXPECT_EQ(client->Submit(dots).status().code(), StatusCode::kPermissionDenied);
  SubmitRequest bad_opts = PathRequest();
  bad_opts.options.frame_step = 0;
  auto s = client->Submit(bad_opts).status();
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("options.capture.frame_step"), std::string::npos) << s.message();
  // A capture that fails validation: its calibration is broken.
  const fs::path broken = capture_->parent_path() / "broken";
  fs::remove_all(broken);
  fs::copy(*capture_, broken, fs::copy_options::recursive);
  std::ofstream(broken / "intri.yml") << "%YAML:1.0\nnames: [\"01\"]\n";
  SubmitRequest br = PathRequest();
  br.server_path = broken.string();
  auto bs = client->Submit(br).status();
  EXPECT_EQ(bs.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(bs.message().find("intri.yml"), std::string::npos) << bs.message();
  SubmitRequest no_upload;
  no_upload.upload_id = "0123456789abcdef";
  EXPECT_EQ(client->Submit(no_upload).status().code(), StatusCode::kNotFound);
  // The per-tenant queue limit (no workers: jobs stay queued).
  ASSERT_TRUE(client->Submit(PathRequest()).ok());
  ASSERT_TRUE(client->Submit(PathRequest()).ok());
  EXPECT_EQ(client->Submit(PathRequest()).status().code(), StatusCode::kResourceExhausted);
  EXPECT_TRUE(Client(kBob)->Submit(PathRequest()).ok()) << "bob has his own limit";
  // Raw requests the client never makes.
  auto stub = v1::CaptureService::NewStub(
      grpc::CreateChannel(server_->address(), grpc::InsecureChannelCredentials()));
  grpc::ClientContext ctx;
  ctx.AddMetadata("authorization", std::string("Bearer ") + kAlice);
  v1::SubmitJobRequest req;
  req.mutable_capture()->set_server_path(capture_->string());
  v1::Job out;
  EXPECT_EQ(stub->SubmitJob(&ctx, req, &out).error_code(), grpc::StatusCode::INVALID_ARGUMENT)
      << "kind unspecified";
}

grpc::Status RawUpload(const std::string& address, const std::string& bytes, int64_t declared,
                       const std::string& sha) {
  auto stub = v1::CaptureService::NewStub(
      grpc::CreateChannel(address, grpc::InsecureChannelCredentials()));
  grpc::ClientContext ctx;
  ctx.AddMetadata("authorization", std::string("Bearer ") + kAlice);
  v1::Upload resp;
  auto w = stub->UploadCapture(&ctx, &resp);
  v1::UploadCaptureRequest m;
  m.mutable_header()->set_size_bytes(declared);
  m.mutable_header()->set_sha256(sha);
  m.mutable_header()->set_file_name("cap.tar.gz");
  w->Write(m);
  m.Clear();
  m.set_chunk(bytes);
  w->Write(m);
  w->WritesDone();
  return w->Finish();
}

TEST_F(ServerTest, UploadsAndTheirFailures) {
  ServiceLimits limits;
  limits.max_upload_bytes = 64 << 20;
  StartServer("upload", 4, 10, limits);
  auto client = Client();
  auto up = client->Upload(*capture_);
  ASSERT_TRUE(up.ok()) << up.status().ToString();
  EXPECT_EQ(up->cameras.size(), 4u);
  SubmitRequest r;
  r.upload_id = up->id;
  r.kind = PipelineKind::kBodyModel;
  auto job = client->Submit(r);
  ASSERT_TRUE(job.ok()) << job.status().ToString();
  auto done = client->Watch(job->id, {});
  ASSERT_TRUE(done.ok());
  EXPECT_EQ(done->state, JobState::kSucceeded);
  // Bob cannot use alice's upload.
  EXPECT_EQ(Client(kBob)->Submit(r).status().code(), StatusCode::kNotFound);

  const std::string bytes(1000, 'z');
  Sha256 sha;
  sha.Update(bytes);
  const std::string digest = sha.HexDigest();
  EXPECT_EQ(RawUpload(server_->address(), bytes, 2000, digest).error_code(),
            grpc::StatusCode::DATA_LOSS)
      << "truncated";
  EXPECT_EQ(RawUpload(server_->address(), bytes, 1000, std::string(64, '0')).error_code(),
            grpc::StatusCode::DATA_LOSS)
      << "checksum";
  const grpc::Status corrupt = RawUpload(server_->address(), bytes, 1000, digest);
  EXPECT_EQ(corrupt.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << corrupt.error_message();
  EXPECT_NE(corrupt.error_message().find("cap.tar.gz"), std::string::npos);
  EXPECT_EQ(RawUpload(server_->address(), bytes, int64_t{1} << 40, digest).error_code(),
            grpc::StatusCode::RESOURCE_EXHAUSTED)
      << "over the size limit";
  // Nothing of the failed uploads is left behind.
  int left = 0;
  for (auto& e : fs::directory_iterator(data_ / "data" / "uploads")) left += e.is_directory();
  EXPECT_EQ(left, 1);
}

TEST_F(ServerTest, FailedAndCancelledJobsKeepTheirLogs) {
  StartServer("fail", 40, 25);
  auto client = Client();
  SubmitRequest failing = PathRequest();
  failing.options.first_frame = 1;  // the fake pipeline's marker: fail mid-way
  auto job = client->Submit(failing);
  ASSERT_TRUE(job.ok()) << job.status().ToString();
  auto good = client->Submit(PathRequest());
  auto done = client->Watch(job->id, {});
  ASSERT_TRUE(done.ok());
  EXPECT_EQ(done->state, JobState::kFailed);
  EXPECT_EQ(done->error.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(done->error.message().find("camera 01"), std::string::npos);
  ASSERT_TRUE(client->Download(job->id, "job.log", data_ / "fail.log").ok());
  std::ifstream in(data_ / "fail.log");
  std::string log((std::istreambuf_iterator<char>(in)), {});
  EXPECT_NE(log.find("failed"), std::string::npos) << log;
  // The other job is unharmed.
  EXPECT_EQ(client->Watch(good->id, {})->state, JobState::kSucceeded);
  // Cancel a running job.
  auto slow = client->Submit(PathRequest());
  while (client->Get(slow->id)->state != JobState::kRunning) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  ASSERT_TRUE(client->Cancel(slow->id).ok());
  auto cancelled = client->Watch(slow->id, {});
  EXPECT_EQ(cancelled->state, JobState::kCancelled);
  EXPECT_TRUE(client->Delete(slow->id).ok());
  EXPECT_EQ(client->Get(slow->id).status().code(), StatusCode::kNotFound);
}

TEST_F(ServerTest, FiftySubmissionsAndAHundredWatchers) {
  StartServer("load", 5, 5);
  std::vector<std::string> ids(50);
  std::vector<std::thread> threads;
  std::atomic<int> failures{0};
  for (int i = 0; i < 50; ++i) {
    threads.emplace_back([&, i] {
      auto job = Client()->Submit(PathRequest());
      if (!job.ok()) {
        ++failures;
        return;
      }
      ids[i] = job->id;
    });
  }
  for (auto& t : threads) t.join();
  threads.clear();
  ASSERT_EQ(failures.load(), 0);
  std::atomic<int> succeeded{0};
  for (int w = 0; w < 100; ++w) {
    threads.emplace_back([&, w] {
      auto done = Client()->Watch(ids[w % 50], {});
      if (done.ok() && done->state == JobState::kSucceeded) ++succeeded;
    });
  }
  for (auto& t : threads) t.join();
  EXPECT_EQ(succeeded.load(), 100);
  // Every job is listed once.
  std::set<std::string> listed;
  std::string token;
  do {
    auto page = Client()->List(20, token);
    ASSERT_TRUE(page.ok());
    for (auto& j : page->jobs) EXPECT_TRUE(listed.insert(j.id).second) << "listed twice";
    token = page->next_page_token;
  } while (!token.empty());
  EXPECT_EQ(listed.size(), 50u);
}

TEST_F(ServerTest, DrainQueuesRunningJobsAgainAndARestartFinishesThem) {
  StartServer("drain", 200, 20, {}, 1);
  auto client = Client();
  auto job = client->Submit(PathRequest());
  while (client->Get(job->id)->state != JobState::kRunning) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  server_->Shutdown();  // grace 0: interrupted at once
  server_.reset();
  StartServer("drain", 3, 5, {}, 1, /*fresh=*/false);  // same data folder, a quick pipeline this time
  auto again = Client();
  auto done = again->Watch(job->id, {});
  ASSERT_TRUE(done.ok()) << done.status().ToString();
  EXPECT_EQ(done->state, JobState::kSucceeded);
  EXPECT_EQ(done->attempts, 2);
  EXPECT_EQ(again->List(10, "")->jobs.size(), 1u) << "no duplicate";
}

// Prints how many SubmitJob calls a second the server accepts (4 client threads, no workers, so
// the figure is the API and the store alone, including each submission's capture check). It
// asserts only that every call succeeded: the rate depends on the machine.
TEST_F(ServerTest, SubmitRate) {
  ServiceLimits limits;
  limits.max_queued_jobs = 0;
  StartServer("rate", 1, 1, limits, /*workers=*/0);
  const int kThreads = 4, kPerThread = 50;
  std::atomic<int> ok{0};
  const auto start = std::chrono::steady_clock::now();
  std::vector<std::thread> threads;
  for (int t = 0; t < kThreads; ++t) {
    threads.emplace_back([&] {
      auto client = Client();
      for (int i = 0; i < kPerThread; ++i) ok += client->Submit(PathRequest()).ok();
    });
  }
  for (auto& t : threads) t.join();
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  EXPECT_EQ(ok.load(), kThreads * kPerThread);
  std::printf("SubmitJob: %d calls in %.2f s = %.0f jobs/s\n", ok.load(), seconds,
              ok.load() / seconds);
}

}  // namespace
}  // namespace mocap
