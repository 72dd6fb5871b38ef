// Server-side capture paths: a job may read a folder only if it lies under one of the configured
// capture roots once `..` and symbolic links are resolved.
#pragma once

#include <filesystem>
#include <vector>

#include "model/status.h"

namespace mocap {

class CaptureRoots {
 public:
  // Each root must exist and be a folder; it is kept in canonical form.
  static Result<CaptureRoots> Create(const std::vector<std::filesystem::path>& roots);

  // The canonical folder `path` names, if it exists and lies under (or is) a root; otherwise
  // PermissionDenied (outside every root, or no roots configured), NotFound, or
  // InvalidArgument (not a folder). A relative path is taken relative to the first root.
  Result<std::filesystem::path> Resolve(const std::filesystem::path& path) const;
  const std::vector<std::filesystem::path>& roots() const { return roots_; }

 private:
  std::vector<std::filesystem::path> roots_;  // canonical
};

// True if canonical `path` is `root` or lies inside it (component-wise, so /data2 is not under
// /data).
bool IsWithin(const std::filesystem::path& path, const std::filesystem::path& root);

}  // namespace mocap
