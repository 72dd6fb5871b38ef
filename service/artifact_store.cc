#include "service/artifact_store.h"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <fstream>

#include "service/capture_roots.h"
#include "service/job.h"

namespace fs = std::filesystem;

namespace mocap {

bool IsTemporaryName(const std::string& file_name) {
  return file_name.find(".tmp") != std::string::npos ||
         (file_name.size() > 5 && file_name.compare(file_name.size() - 5, 5, ".part") == 0);
}

Result<ArtifactStore> ArtifactStore::Open(const fs::path& data_dir) {
  std::error_code ec;
  for (const fs::path& p : {data_dir, data_dir / "jobs", data_dir / "uploads"}) {
    fs::create_directories(p, ec);
    if (ec) return Internal("--data-dir " + p.string() + ": " + ec.message());
  }
  ArtifactStore store;
  store.data_dir_ = fs::canonical(data_dir, ec);
  if (ec) return Internal("--data-dir " + data_dir.string() + ": " + ec.message());
  return store;
}

fs::path ArtifactStore::JobDir(const std::string& id) const { return data_dir_ / "jobs" / id; }
fs::path ArtifactStore::ResultDir(const std::string& id) const { return JobDir(id) / "result"; }
fs::path ArtifactStore::LogPath(const std::string& id) const { return JobDir(id) / "job.log"; }
fs::path ArtifactStore::UploadDir(const std::string& id) const {
  return data_dir_ / "uploads" / id;
}

Result<std::string> ArtifactStore::NodeId() const {
  const fs::path path = data_dir_ / "node";
  std::ifstream in(path);
  std::string id;
  if (in >> id && !id.empty()) return id;
  id = NewId();
  MOCAP_RETURN_IF_ERROR(WriteFileAtomically(path, id + "\n"));
  return id;
}

Result<std::vector<ArtifactFile>> ArtifactStore::ListResult(const std::string& id) const {
  std::vector<ArtifactFile> files;
  const fs::path root = ResultDir(id);
  std::error_code ec;
  if (!fs::is_directory(root)) return files;
  for (auto it = fs::recursive_directory_iterator(root, ec); !ec && it != fs::end(it);
       it.increment(ec)) {
    if (!it->is_regular_file() || it->is_symlink()) continue;
    if (IsTemporaryName(it->path().filename().string())) continue;
    files.push_back({it->path().lexically_relative(root).generic_string(),
                     static_cast<int64_t>(it->file_size())});
  }
  if (ec) return Internal(root.string() + ": " + ec.message());
  std::sort(files.begin(), files.end(),
            [](const ArtifactFile& a, const ArtifactFile& b) { return a.path < b.path; });
  return files;
}

Status ArtifactStore::RemoveTemporaries(const std::string& id) const {
  const fs::path root = ResultDir(id);
  if (!fs::is_directory(root)) return Status::Ok();
  std::vector<fs::path> doomed;
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(root, ec); !ec && it != fs::end(it);
       it.increment(ec)) {
    if (it->is_regular_file() && IsTemporaryName(it->path().filename().string())) {
      doomed.push_back(it->path());
    }
  }
  for (const fs::path& p : doomed) fs::remove(p, ec);
  return Status::Ok();
}

Result<fs::path> ArtifactStore::ResolveDownload(const std::string& id,
                                                const std::string& relative) const {
  if (relative.empty()) return InvalidArgument("path: empty");
  const fs::path rel(relative);
  if (rel.is_absolute()) return InvalidArgument("path: " + relative + ": must be relative");
  for (const fs::path& part : rel) {
    if (part == "..") return InvalidArgument("path: " + relative + ": '..' not allowed");
  }
  const fs::path candidate =
      relative == "job.log" ? LogPath(id) : ResultDir(id) / rel.lexically_normal();
  if (IsTemporaryName(candidate.filename().string())) {
    return NotFound("path: " + relative + ": no such artifact");
  }
  std::error_code ec;
  const fs::path canonical = fs::canonical(candidate, ec);
  if (ec || !fs::is_regular_file(canonical)) {
    return NotFound("path: " + relative + ": no such artifact");
  }
  if (!IsWithin(canonical, JobDir(id))) {
    return InvalidArgument("path: " + relative + ": outside the job's result folder");
  }
  return canonical;
}

Status ArtifactStore::RemoveJob(const std::string& id) const {
  std::error_code ec;
  fs::remove_all(JobDir(id), ec);
  if (ec) return Internal(JobDir(id).string() + ": " + ec.message());
  return Status::Ok();
}

}  // namespace mocap
