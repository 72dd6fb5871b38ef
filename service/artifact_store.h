// The service's files under its data folder:
//
//   DATA/jobs.db                      the job store (SqliteJobStore)
//   DATA/node                         this server's node id (kept across restarts)
//   DATA/jobs/<id>/result/            the job's result folder (the pipeline's out_dir)
//   DATA/jobs/<id>/job.log            the job's log, kept when it fails
//   DATA/uploads/<id>/archive         an upload's archive while it arrives (.part) and after
//   DATA/uploads/<id>/files/          its extracted contents
//
// Files that the service writes itself are written to a temporary name and renamed when whole;
// the pipeline does the same for its outputs, so a name containing ".tmp" is never an artifact.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "model/status.h"
#include "recon/export/atomic_file.h"  // WriteFileAtomically

namespace mocap {

struct ArtifactFile {
  std::string path;  // relative to the result folder, '/'-separated
  int64_t size_bytes = 0;
};

class ArtifactStore {
 public:
  // Creates DATA/, DATA/jobs/ and DATA/uploads/ as needed.
  static Result<ArtifactStore> Open(const std::filesystem::path& data_dir);

  const std::filesystem::path& data_dir() const { return data_dir_; }
  std::filesystem::path JobDir(const std::string& id) const;
  std::filesystem::path ResultDir(const std::string& id) const;
  std::filesystem::path LogPath(const std::string& id) const;
  std::filesystem::path UploadDir(const std::string& id) const;

  // This server's node id, created on first use and kept in DATA/node.
  Result<std::string> NodeId() const;

  // Every whole file of the job's result folder, sorted by path (temporary files left by an
  // interrupted run are not listed).
  Result<std::vector<ArtifactFile>> ListResult(const std::string& id) const;
  // Removes temporary files that an interrupted run left in the result folder.
  Status RemoveTemporaries(const std::string& id) const;
  // The file a download of `relative` in job `id` reads: "job.log", or a whole file of the result
  // folder. `relative` must be a plain relative path (no `..`, not absolute), and the resolved
  // file (after links) must lie inside the job's folder; otherwise InvalidArgument or NotFound.
  Result<std::filesystem::path> ResolveDownload(const std::string& id,
                                                const std::string& relative) const;
  // Removes the job's folder.
  Status RemoveJob(const std::string& id) const;

 private:
  std::filesystem::path data_dir_;  // canonical
};

// True for a name the pipeline or the service uses while a file is being written.
bool IsTemporaryName(const std::string& file_name);

}  // namespace mocap
