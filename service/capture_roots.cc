#include "service/capture_roots.h"

namespace fs = std::filesystem;

namespace mocap {

bool IsWithin(const fs::path& path, const fs::path& root) {
  auto p = path.begin();
  for (auto r = root.begin(); r != root.end(); ++r, ++p) {
    if (r->empty()) continue;  // a trailing separator
    if (p == path.end() || *p != *r) return false;
  }
  return true;
}

Result<CaptureRoots> CaptureRoots::Create(const std::vector<fs::path>& roots) {
  CaptureRoots out;
  for (const fs::path& root : roots) {
    std::error_code ec;
    const fs::path canonical = fs::canonical(root, ec);
    if (ec) return NotFound("--capture-root " + root.string() + ": " + ec.message());
    if (!fs::is_directory(canonical)) {
      return InvalidArgument("--capture-root " + root.string() + ": not a folder");
    }
    out.roots_.push_back(canonical);
  }
  return out;
}

Result<fs::path> CaptureRoots::Resolve(const fs::path& path) const {
  if (roots_.empty()) {
    return Status(StatusCode::kPermissionDenied,
                  "capture.server_path: this server takes no server-side paths (it was started "
                  "without --capture-root); upload the capture instead");
  }
  if (path.empty()) return InvalidArgument("capture.server_path: empty");
  const fs::path full = path.is_absolute() ? path : roots_.front() / path;
  std::error_code ec;
  // canonical resolves every symbolic link and `..`, so the check below sees the real folder.
  const fs::path canonical = fs::canonical(full, ec);
  if (ec) {
    // Do not tell a caller whether a path outside the roots exists.
    const fs::path lexical = full.lexically_normal();
    for (const fs::path& root : roots_) {
      if (IsWithin(lexical, root)) {
        return NotFound("capture.server_path: " + path.string() + ": no such folder");
      }
    }
    return Status(StatusCode::kPermissionDenied,
                  "capture.server_path: " + path.string() + " is not under a capture root");
  }
  bool inside = false;
  for (const fs::path& root : roots_) inside = inside || IsWithin(canonical, root);
  if (!inside) {
    return Status(StatusCode::kPermissionDenied,
                  "capture.server_path: " + path.string() +
                      " is not under a capture root (after resolving links and '..')");
  }
  if (!fs::is_directory(canonical)) {
    return InvalidArgument("capture.server_path: " + path.string() + ": not a folder");
  }
  return canonical;
}

}  // namespace mocap
