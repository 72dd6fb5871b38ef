// The service's parts without a network: the SQLite job store, tokens, capture roots, archive
// extraction and its safety rules, and the checking of job options.
#include <archive.h>
#include <archive_entry.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <set>
#include <thread>

#include "service/archive_extract.h"
#include "service/artifact_store.h"
#include "service/auth.h"
#include "service/capture_roots.h"
#include "service/proto_convert.h"
#include "service/sqlite_job_store.h"
#include "tests/support/expect_error.h"
#include "tests/support/test_data.h"

namespace fs = std::filesystem;

namespace mocap {
namespace {

using testing::ExpectError;
using testing::ScratchDir;

JobRecord NewJob(const std::string& tenant, const std::string& key = "") {
  JobRecord j;
  j.id = NewId();
  j.tenant = tenant;
  j.kind = PipelineKind::kHulls;
  j.capture_dir = "/captures/a";
  j.idempotency_key = key;
  j.create_time_ms = NowMs();
  return j;
}

TEST(SqliteJobStore, CreateGetIdempotencyAndTenants) {
  auto store = SqliteJobStore::Open(ScratchDir("store_basic") / "jobs.db");
  ASSERT_TRUE(store.ok()) << store.status().ToString();
  auto a = (*store)->Create(NewJob("alice", "k1"), 0);
  ASSERT_TRUE(a.ok());
  EXPECT_TRUE(a->second);
  // The same key from the same tenant: the existing job, not a new one.
  auto again = (*store)->Create(NewJob("alice", "k1"), 0);
  ASSERT_TRUE(again.ok());
  EXPECT_FALSE(again->second);
  EXPECT_EQ(again->first.id, a->first.id);
  // The same key from another tenant is another job.
  auto b = (*store)->Create(NewJob("bob", "k1"), 0);
  ASSERT_TRUE(b.ok());
  EXPECT_TRUE(b->second);
  EXPECT_NE(b->first.id, a->first.id);
  // A tenant does not see another's job.
  EXPECT_EQ((*store)->Get("bob", a->first.id).status().code(), StatusCode::kNotFound);
  EXPECT_TRUE((*store)->Get("alice", a->first.id).ok());
}

TEST(SqliteJobStore, QueueLimitPerTenant) {
  auto store = SqliteJobStore::Open(ScratchDir("store_limit") / "jobs.db");
  ASSERT_TRUE(store.ok());
  for (int i = 0; i < 3; ++i) ASSERT_TRUE((*store)->Create(NewJob("alice"), 3).ok());
  auto over = (*store)->Create(NewJob("alice"), 3);
  EXPECT_EQ(over.status().code(), StatusCode::kResourceExhausted);
  ExpectError(over.status(), {"alice", "limit 3"}, "fourth queued job");
  EXPECT_TRUE((*store)->Create(NewJob("bob"), 3).ok()) << "the limit is per tenant";
}

TEST(SqliteJobStore, ClaimsAreExclusiveAcrossThreads) {
  auto store = SqliteJobStore::Open(ScratchDir("store_claim") / "jobs.db");
  ASSERT_TRUE(store.ok());
  const int kJobs = 40;
  for (int i = 0; i < kJobs; ++i) ASSERT_TRUE((*store)->Create(NewJob("t"), 0).ok());
  std::mutex mutex;
  std::multiset<std::string> claimed;
  std::vector<std::thread> threads;
  for (int t = 0; t < 4; ++t) {
    threads.emplace_back([&] {
      while (true) {
        auto job = (*store)->ClaimNext("node");
        ASSERT_TRUE(job.ok());
        if (!job->has_value()) return;
        std::lock_guard<std::mutex> lock(mutex);
        claimed.insert((*job)->id);
      }
    });
  }
  for (auto& t : threads) t.join();
  EXPECT_EQ(claimed.size(), static_cast<size_t>(kJobs));
  for (const auto& id : claimed) EXPECT_EQ(claimed.count(id), 1u) << id << " claimed twice";
}

TEST(SqliteJobStore, ListPagesNewestFirstAndFilters) {
  auto store = SqliteJobStore::Open(ScratchDir("store_list") / "jobs.db");
  ASSERT_TRUE(store.ok());
  std::vector<std::string> ids;
  for (int i = 0; i < 7; ++i) ids.push_back((*store)->Create(NewJob("t"), 0)->first.id);
  std::vector<std::string> seen;
  std::string token;
  do {
    auto page = (*store)->List("t", {}, 3, token);
    ASSERT_TRUE(page.ok());
    EXPECT_LE(page->jobs.size(), 3u);
    for (auto& j : page->jobs) seen.push_back(j.id);
    token = page->next_page_token;
  } while (!token.empty());
  ASSERT_EQ(seen.size(), ids.size());
  for (size_t i = 0; i < ids.size(); ++i) EXPECT_EQ(seen[i], ids[ids.size() - 1 - i]);
  // Filter by state: claim one, it is the only running one.
  auto claimed = (*store)->ClaimNext("n");
  ASSERT_TRUE(claimed.ok() && claimed->has_value());
  JobFilter running;
  running.states = {JobState::kRunning};
  auto page = (*store)->List("t", running, 10, "");
  ASSERT_TRUE(page.ok());
  ASSERT_EQ(page->jobs.size(), 1u);
  EXPECT_EQ(page->jobs[0].id, (*claimed)->id);
  EXPECT_EQ((*store)->List("t", {}, 10, "garbage").status().code(), StatusCode::kInvalidArgument);
}

TEST(SqliteJobStore, CancelDeleteRequeueAndReopen) {
  const fs::path db = ScratchDir("store_life") / "jobs.db";
  std::string queued, running;
  {
    auto store = SqliteJobStore::Open(db);
    ASSERT_TRUE(store.ok());
    queued = (*store)->Create(NewJob("t"), 0)->first.id;
    running = (*store)->Create(NewJob("t"), 0)->first.id;
    // The first claim takes the oldest: `queued`; claim again for `running`.
    auto first = (*store)->ClaimNext("node-a");
    ASSERT_EQ((*first)->id, queued);
    ASSERT_TRUE((*store)->Requeue(queued).ok());
    auto c = (*store)->RequestCancel("t", queued, "cancelled");
    ASSERT_TRUE(c.ok());
    EXPECT_EQ(c->state, JobState::kCancelled);
    auto second = (*store)->ClaimNext("node-a");
    ASSERT_EQ((*second)->id, running);
    auto flagged = (*store)->RequestCancel("t", running, "");
    EXPECT_EQ(flagged->state, JobState::kRunning);
    EXPECT_TRUE(flagged->cancel_requested);
    EXPECT_TRUE(*(*store)->UpdateProgress(running, {"hull", 0.5, 3, "frame 3"}));
    EXPECT_EQ((*store)->Delete("t", running).code(), StatusCode::kFailedPrecondition);
    EXPECT_TRUE((*store)->Delete("t", queued).ok());
    EXPECT_EQ((*store)->Get("t", queued).status().code(), StatusCode::kNotFound);
  }
  // Reopened as after a crash: the job node-a was running goes back to the queue, once.
  auto store = SqliteJobStore::Open(db);
  ASSERT_TRUE(store.ok());
  EXPECT_EQ(*(*store)->RequeueRunning("node-b"), 0) << "another node's jobs are left alone";
  EXPECT_EQ(*(*store)->RequeueRunning("node-a"), 1);
  auto job = (*store)->Get("t", running);
  EXPECT_EQ(job->state, JobState::kQueued);
  EXPECT_EQ(job->attempts, 1);
  EXPECT_EQ(job->frame, 3);
  auto again = (*store)->ClaimNext("node-a");
  EXPECT_EQ((*again)->attempts, 2);
}

TEST(TokenTable, ParsesAndAuthenticates) {
  auto t = TokenTable::Parse(
      "# tokens\n0123456789abcdef0123 alice\n\n  fedcba9876543210fedc bob # second\n", "tokens");
  ASSERT_TRUE(t.ok()) << t.status().ToString();
  EXPECT_EQ(*t->Authenticate("Bearer 0123456789abcdef0123"), "alice");
  EXPECT_EQ(*t->Authenticate("Bearer fedcba9876543210fedc"), "bob");
  EXPECT_EQ(t->Authenticate("Bearer 0123456789abcdef0124").status().code(),
            StatusCode::kUnauthenticated);
  EXPECT_EQ(t->Authenticate("").status().code(), StatusCode::kUnauthenticated);
  EXPECT_EQ(t->Authenticate("0123456789abcdef0123").status().code(),
            StatusCode::kUnauthenticated);
  ExpectError(TokenTable::Parse("short alice\n", "tokens").status(), {"tokens: line 1", "16"},
              "short token");
  ExpectError(TokenTable::Parse("0123456789abcdef0123\n", "tokens").status(), {"line 1"},
              "no tenant");
  ExpectError(
      TokenTable::Parse("0123456789abcdef0123 a\n0123456789abcdef0123 b\n", "tokens").status(),
      {"line 2", "already"}, "duplicate token");
  ExpectError(TokenTable::Parse("0123456789abcdef0123 a/b\n", "tokens").status(), {"a/b"},
              "bad tenant");
}

TEST(CaptureRoots, ResolvesDotsAndLinksBeforeChecking) {
  const fs::path dir = ScratchDir("roots");
  fs::create_directories(dir / "root" / "cap");
  fs::create_directories(dir / "outside" / "secret");
  fs::create_directory_symlink(dir / "outside", dir / "root" / "escape");
  auto roots = CaptureRoots::Create({dir / "root"});
  ASSERT_TRUE(roots.ok());
  EXPECT_TRUE(roots->Resolve(dir / "root" / "cap").ok());
  EXPECT_TRUE(roots->Resolve("cap").ok()) << "relative to the first root";
  EXPECT_EQ(roots->Resolve(dir / "root" / ".." / "outside").status().code(),
            StatusCode::kPermissionDenied);
  EXPECT_EQ(roots->Resolve(dir / "root" / "escape" / "secret").status().code(),
            StatusCode::kPermissionDenied);
  EXPECT_EQ(roots->Resolve(dir / "root" / "missing").status().code(), StatusCode::kNotFound);
  EXPECT_EQ(roots->Resolve("/etc").status().code(), StatusCode::kPermissionDenied);
  // A sibling whose name starts like the root is not inside it.
  fs::create_directories(dir / "root2");
  EXPECT_EQ(roots->Resolve(dir / "root2").status().code(), StatusCode::kPermissionDenied);
  auto none = CaptureRoots::Create({});
  EXPECT_EQ(none->Resolve(dir / "root" / "cap").status().code(), StatusCode::kPermissionDenied);
}

// Writes a tar (or .tar.gz) holding `entries`: name -> content; a content starting with "->"
// makes a symbolic link to the rest.
void WriteTar(const fs::path& path, const std::vector<std::pair<std::string, std::string>>& entries,
              bool gzip = false) {
  archive* a = archive_write_new();
  if (gzip) archive_write_add_filter_gzip(a);
  archive_write_set_format_pax_restricted(a);
  ASSERT_EQ(archive_write_open_filename(a, path.c_str()), ARCHIVE_OK);
  for (const auto& [name, content] : entries) {
    archive_entry* e = archive_entry_new();
    archive_entry_set_pathname(e, name.c_str());
    if (content.rfind("->", 0) == 0) {
      archive_entry_set_filetype(e, AE_IFLNK);
      archive_entry_set_symlink(e, content.substr(2).c_str());
      archive_entry_set_perm(e, 0777);
      archive_write_header(a, e);
    } else {
      archive_entry_set_filetype(e, AE_IFREG);
      archive_entry_set_perm(e, 0644);
      archive_entry_set_size(e, static_cast<la_int64_t>(content.size()));
      archive_write_header(a, e);
      archive_write_data(a, content.data(), content.size());
    }
    archive_entry_free(e);
  }
  archive_write_close(a);
  archive_write_free(a);
}

Status Extract(const std::string& name,
               const std::vector<std::pair<std::string, std::string>>& entries,
               ExtractOptions options = {}) {
  const fs::path dir = ScratchDir("extract_" + name);
  WriteTar(dir / "a.tar", entries);
  fs::create_directories(dir / "out");
  options.name = "a.tar";
  return ExtractArchive(dir / "a.tar", dir / "out", options).status();
}

TEST(ArchiveExtract, KeepsEveryEntryInside) {
  EXPECT_TRUE(Extract("ok", {{"cap/intri.yml", "x"}, {"cap/link", "->intri.yml"}}).ok());
  auto abs = Extract("abs", {{"/etc/evil", "x"}});
  EXPECT_EQ(abs.code(), StatusCode::kPermissionDenied);
  ExpectError(abs, {"a.tar", "/etc/evil", "absolute"}, "absolute path");
  auto dots = Extract("dots", {{"cap/../../evil", "x"}});
  EXPECT_EQ(dots.code(), StatusCode::kPermissionDenied);
  ExpectError(dots, {"'..'"}, "dot-dot entry");
  EXPECT_EQ(Extract("link_abs", {{"cap/l", "->/etc"}}).code(), StatusCode::kPermissionDenied);
  EXPECT_EQ(Extract("link_up", {{"cap/l", "->../../etc"}}).code(), StatusCode::kPermissionDenied);
  // Writing through a link (even an allowed one) is refused.
  EXPECT_EQ(Extract("through", {{"cap/sub/x", "1"}, {"cap/l", "->sub"}, {"cap/l/y", "2"}}).code(),
            StatusCode::kPermissionDenied);
  EXPECT_FALSE(Extract("dup", {{"cap/a", "1"}, {"cap/a", "2"}}).ok()) << "repeated entry";
  ExtractOptions small;
  small.max_bytes = 10;
  EXPECT_EQ(Extract("bomb", {{"cap/big", std::string(100, 'x')}}, small).code(),
            StatusCode::kResourceExhausted);
  ExtractOptions few;
  few.max_entries = 2;
  EXPECT_EQ(Extract("many", {{"a", "1"}, {"b", "2"}, {"c", "3"}}, few).code(),
            StatusCode::kResourceExhausted);
}

TEST(ArchiveExtract, CorruptAndTruncatedArchives) {
  const fs::path dir = ScratchDir("extract_corrupt");
  WriteTar(dir / "good.tar.gz", {{"cap/intri.yml", std::string(5000, 'k')}}, true);
  std::ifstream in(dir / "good.tar.gz", std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(in)), {});
  std::ofstream(dir / "cut.tar.gz", std::ios::binary) << bytes.substr(0, bytes.size() / 2);
  std::ofstream(dir / "noise.zip", std::ios::binary) << std::string(300, '\x17');
  fs::create_directories(dir / "o1");
  fs::create_directories(dir / "o2");
  auto cut = ExtractArchive(dir / "cut.tar.gz", dir / "o1", {});
  EXPECT_FALSE(cut.ok()) << "a truncated archive";
  ExpectError(cut.status(), {"cut.tar.gz"}, "truncated");
  auto noise = ExtractArchive(dir / "noise.zip", dir / "o2", {});
  EXPECT_EQ(noise.status().code(), StatusCode::kInvalidArgument);
}

TEST(ToPipelineOptions, NamesEveryBadField) {
  v1::JobOptions o;
  o.mutable_capture()->set_frame_step(0);
  o.mutable_hulls()->set_voxel_size(2.0);
  o.mutable_fit()->set_fit_frames(0);
  std::vector<FieldViolation> v;
  auto r = ToPipelineOptions(o, PipelineKind::kMotion, {}, &v);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  std::set<std::string> fields;
  for (auto& f : v) fields.insert(f.field);
  EXPECT_TRUE(fields.count("options.capture.frame_step"));
  EXPECT_TRUE(fields.count("options.hulls.voxel_size"));
  EXPECT_TRUE(fields.count("options.fit.fit_frames"));
  v1::JobOptions good;
  good.mutable_capture()->set_end_frame(4);
  good.mutable_fit()->set_fit_frames(2);
  auto ok = ToPipelineOptions(good, PipelineKind::kBodyModel, {}, &v);
  ASSERT_TRUE(ok.ok()) << ok.status().ToString();
  EXPECT_EQ(ok->capture.end_frame, 4);
  EXPECT_EQ(ok->fit.fit_frames, 2);
  EXPECT_EQ(ok->kind, PipelineKind::kBodyModel);
}

TEST(ProtoStatus, DetailsNameTheInput) {
  const v1::Status s = ToProtoStatus(InvalidArgument("intri.yml: camera 03: K_03: not 3x3"));
  ASSERT_EQ(s.details_size(), 1);
  v1::ErrorInfo info;
  ASSERT_TRUE(s.details(0).UnpackTo(&info));
  EXPECT_EQ(info.metadata().at("camera"), "03");
  EXPECT_EQ(info.metadata().at("file"), "intri.yml");
  EXPECT_EQ(ParseJobId("jobs/0123456789abcdef"), "0123456789abcdef");
  EXPECT_EQ(ParseJobId("../../etc/passwd"), "");
}

TEST(ArtifactStore, DownloadsStayInsideTheJob) {
  auto store = ArtifactStore::Open(ScratchDir("artifacts"));
  ASSERT_TRUE(store.ok());
  const std::string id = "0123456789abcdef";
  fs::create_directories(store->ResultDir(id) / "hulls");
  std::ofstream(store->ResultDir(id) / "hulls" / "000000.ply") << "ply";
  std::ofstream(store->ResultDir(id) / "body.glb.tmp-1-2") << "half";
  std::ofstream(store->data_dir() / "secret") << "s";
  fs::create_symlink(store->data_dir() / "secret", store->ResultDir(id) / "leak");
  auto files = store->ListResult(id);
  ASSERT_TRUE(files.ok());
  ASSERT_EQ(files->size(), 1u) << "temporaries and links are not artifacts";
  EXPECT_EQ((*files)[0].path, "hulls/000000.ply");
  EXPECT_TRUE(store->ResolveDownload(id, "hulls/000000.ply").ok());
  EXPECT_FALSE(store->ResolveDownload(id, "../../secret").ok());
  EXPECT_FALSE(store->ResolveDownload(id, "/etc/passwd").ok());
  EXPECT_FALSE(store->ResolveDownload(id, "leak").ok());
  EXPECT_FALSE(store->ResolveDownload(id, "body.glb.tmp-1-2").ok());
}

}  // namespace
}  // namespace mocap
