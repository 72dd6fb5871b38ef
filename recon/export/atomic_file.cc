#include "recon/export/atomic_file.h"

#include <fcntl.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <system_error>

namespace mocap {

namespace fs = std::filesystem;

namespace {

std::string ErrnoText(int error) { return std::strerror(error); }

void RemoveQuietly(const fs::path& p) {
  std::error_code ec;
  fs::remove(p, ec);
}

// The folder holding `path` ("." for a bare file name).
fs::path FolderOf(const fs::path& path) {
  const fs::path parent = path.parent_path();
  return parent.empty() ? fs::path(".") : parent;
}

// fsync of a file or folder opened read-only (enough for fsync on Linux).
Status SyncPath(const fs::path& p, bool directory, const std::string& where) {
  const int fd = ::open(p.c_str(), O_RDONLY | O_CLOEXEC | (directory ? O_DIRECTORY : 0));
  if (fd < 0) return Internal(where + ": cannot open " + p.string() + ": " + ErrnoText(errno));
  const int r = ::fsync(fd);
  const int error = errno;
  ::close(fd);
  if (r != 0) return Internal(where + ": fsync of " + p.string() + " failed: " + ErrnoText(error));
  return Status::Ok();
}

}  // namespace

fs::path TemporaryPathFor(const fs::path& path) {
  static std::atomic<unsigned long> counter{0};
  const unsigned long n = counter.fetch_add(1);
  return fs::path(path.string() + ".tmp-" + std::to_string(::getpid()) + "-" + std::to_string(n));
}

Status WriteFileAtomically(const fs::path& path, const std::string& bytes) {
  const std::string where = path.string();
  if (path.empty() || path.filename().empty()) {
    return InvalidArgument("cannot write '" + where + "': not a file name");
  }
  const fs::path tmp = TemporaryPathFor(path);
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (fd < 0) {
    const int error = errno;
    return {error == EACCES || error == EPERM || error == EROFS ? StatusCode::kPermissionDenied
                                                                : StatusCode::kInternal,
            where + ": cannot be written (temporary " + tmp.filename().string() +
                "): " + ErrnoText(error)};
  }
  size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      const int error = errno;
      ::close(fd);
      RemoveQuietly(tmp);
      return {error == ENOSPC || error == EDQUOT ? StatusCode::kResourceExhausted
                                                 : StatusCode::kInternal,
              where + ": write failed: " + ErrnoText(error)};
    }
    done += static_cast<size_t>(n);
  }
  if (::fsync(fd) != 0) {
    const int error = errno;
    ::close(fd);
    RemoveQuietly(tmp);
    return Internal(where + ": fsync failed: " + ErrnoText(error));
  }
  if (::close(fd) != 0) {
    const int error = errno;
    RemoveQuietly(tmp);
    return Internal(where + ": close failed: " + ErrnoText(error));
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    const int error = errno;
    RemoveQuietly(tmp);
    return Internal(where + ": cannot replace it: " + ErrnoText(error));
  }
  return SyncPath(FolderOf(path), /*directory=*/true, where);
}

Status ReplaceAtomically(const fs::path& tmp, const fs::path& path) {
  const std::string where = path.string();
  if (FolderOf(tmp).lexically_normal() != FolderOf(path).lexically_normal()) {
    RemoveQuietly(tmp);
    return InvalidArgument(where + ": the temporary " + tmp.string() +
                           " is not in the same folder, so it cannot replace it atomically");
  }
  Status synced = SyncPath(tmp, /*directory=*/false, where);
  if (!synced.ok()) {
    RemoveQuietly(tmp);
    return synced;
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    const int error = errno;
    RemoveQuietly(tmp);
    return Internal(where + ": cannot replace it: " + ErrnoText(error));
  }
  return SyncPath(FolderOf(path), /*directory=*/true, where);
}

}  // namespace mocap
