#include "service/archive_extract.h"

#include <archive.h>
#include <archive_entry.h>
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <memory>
#include <vector>

namespace fs = std::filesystem;

namespace mocap {
namespace {

struct ArchiveDeleter {
  void operator()(archive* a) const { archive_read_free(a); }
};

// A relative path of normal components only: no root, no `..`, no empty name.
Result<fs::path> SafeRelative(const std::string& name, const std::string& what) {
  if (name.empty()) return InvalidArgument(what + ": empty name");
  const fs::path p(name);
  if (p.is_absolute() || p.has_root_name() || p.has_root_directory()) {
    return Status(StatusCode::kPermissionDenied, what + ": absolute path not allowed");
  }
  fs::path out;
  for (const fs::path& part : p) {
    const std::string s = part.string();
    if (s == "..") return Status(StatusCode::kPermissionDenied, what + ": '..' not allowed");
    if (s.empty() || s == ".") continue;
    out /= part;
  }
  if (out.empty()) return InvalidArgument(what + ": names no file");
  return out;
}

// Fails if any existing component of dest/rel (below dest) is a symbolic link, so that nothing is
// written through a link; creates the missing parent folders.
Status PrepareParents(const fs::path& dest, const fs::path& rel, const std::string& what) {
  fs::path cur = dest;
  const fs::path parent = rel.parent_path();
  for (const fs::path& part : parent) {
    cur /= part;
    std::error_code ec;
    const fs::file_status st = fs::symlink_status(cur, ec);
    if (fs::is_symlink(st)) {
      return Status(StatusCode::kPermissionDenied,
                    what + ": writes through the link " + part.string());
    }
    if (!fs::exists(st)) {
      fs::create_directory(cur, ec);
      if (ec) return Internal(what + ": " + ec.message());
    } else if (!fs::is_directory(st)) {
      return InvalidArgument(what + ": " + part.string() + " is a file, not a folder");
    }
  }
  return Status::Ok();
}

}  // namespace

Result<ExtractSummary> ExtractArchive(const fs::path& archive_path, const fs::path& dest,
                                      const ExtractOptions& options) {
  const std::string name = options.name.empty() ? archive_path.string() : options.name;
  std::unique_ptr<archive, ArchiveDeleter> a(archive_read_new());
  if (!a) return Internal("libarchive: out of memory");
  switch (options.format) {
    case ArchiveFormat::kTar:
      archive_read_support_format_tar(a.get());
      break;
    case ArchiveFormat::kTarGz:
      archive_read_support_filter_gzip(a.get());
      archive_read_support_format_tar(a.get());
      break;
    case ArchiveFormat::kZip:
      archive_read_support_format_zip(a.get());
      break;
    case ArchiveFormat::kAuto:
      archive_read_support_filter_gzip(a.get());
      archive_read_support_format_tar(a.get());
      archive_read_support_format_zip(a.get());
      break;
  }
  if (archive_read_open_filename(a.get(), archive_path.c_str(), 1 << 16) != ARCHIVE_OK) {
    return InvalidArgument(name + ": not a readable .tar, .tar.gz or .zip archive: " +
                           archive_error_string(a.get()));
  }
  ExtractSummary summary;
  int entries = 0;
  std::vector<char> buf(1 << 16);
  archive_entry* entry = nullptr;
  while (true) {
    const int r = archive_read_next_header(a.get(), &entry);
    if (r == ARCHIVE_EOF) break;
    if (r != ARCHIVE_OK && r != ARCHIVE_WARN) {
      return DataLoss(name + ": corrupt archive after " + std::to_string(entries) +
                      " entries: " + archive_error_string(a.get()));
    }
    if (++entries > options.max_entries) {
      return Status(StatusCode::kResourceExhausted,
                    name + ": more than " + std::to_string(options.max_entries) + " entries");
    }
    const char* raw = archive_entry_pathname(entry);
    const std::string entry_name = raw ? raw : "";
    const std::string what = name + ": entry '" + entry_name + "'";
    MOCAP_ASSIGN_OR_RETURN(const fs::path rel, SafeRelative(entry_name, what));
    MOCAP_RETURN_IF_ERROR(PrepareParents(dest, rel, what));
    const fs::path target = dest / rel;
    const char* hardlink = archive_entry_hardlink(entry);
    const mode_t type = archive_entry_filetype(entry);
    std::error_code ec;
    if (hardlink != nullptr) {
      MOCAP_ASSIGN_OR_RETURN(const fs::path link_rel, SafeRelative(hardlink, what + " (link)"));
      MOCAP_RETURN_IF_ERROR(PrepareParents(dest, link_rel, what + " (link)"));
      const fs::path source = dest / link_rel;
      if (!fs::is_regular_file(fs::symlink_status(source))) {
        return InvalidArgument(what + ": hard link to '" + hardlink +
                               "', which is not a file extracted before it");
      }
      fs::create_hard_link(source, target, ec);
      if (ec) return InvalidArgument(what + ": " + ec.message());
      ++summary.links;
      continue;
    }
    if (type == AE_IFDIR) {
      const fs::file_status st = fs::symlink_status(target, ec);
      if (fs::is_symlink(st)) {
        return Status(StatusCode::kPermissionDenied, what + ": a link stands where a folder goes");
      }
      if (!fs::exists(st)) {
        fs::create_directory(target, ec);
        if (ec) return Internal(what + ": " + ec.message());
        ++summary.folders;
      }
      continue;
    }
    if (type == AE_IFLNK) {
      const char* to = archive_entry_symlink(entry);
      const std::string link_target = to ? to : "";
      const fs::path t(link_target);
      bool up = false;
      for (const fs::path& part : t) up = up || part == "..";
      if (link_target.empty() || t.is_absolute() || up) {
        return Status(StatusCode::kPermissionDenied,
                      what + ": symbolic link to '" + link_target +
                          "' may point outside the upload (only relative links without '..')");
      }
      fs::create_symlink(t, target, ec);
      if (ec) return InvalidArgument(what + ": " + ec.message());
      ++summary.links;
      continue;
    }
    if (type != AE_IFREG) {
      return Status(StatusCode::kPermissionDenied,
                    what + ": only files, folders and links are allowed");
    }
    // O_EXCL | O_NOFOLLOW: never overwrite an earlier entry, never write through a link.
    const int fd = ::open(target.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_NOFOLLOW | O_CLOEXEC,
                          0644);
    if (fd < 0) {
      return InvalidArgument(what + ": cannot create (" + std::string(std::strerror(errno)) +
                             "; entries may not repeat)");
    }
    struct FdCloser {
      int fd;
      ~FdCloser() { ::close(fd); }
    } closer{fd};
    while (true) {
      const la_ssize_t n = archive_read_data(a.get(), buf.data(), buf.size());
      if (n == 0) break;
      if (n < 0) {
        return DataLoss(what + ": corrupt or truncated data: " + archive_error_string(a.get()));
      }
      summary.bytes += n;
      if (summary.bytes > options.max_bytes) {
        return Status(StatusCode::kResourceExhausted,
                      name + ": extracts to more than " + std::to_string(options.max_bytes) +
                          " bytes");
      }
      for (la_ssize_t done = 0; done < n;) {
        const ssize_t w = ::write(fd, buf.data() + done, static_cast<size_t>(n - done));
        if (w < 0) return Internal(what + ": write failed: " + std::strerror(errno));
        done += w;
      }
    }
    ++summary.files;
  }
  if (entries == 0) return InvalidArgument(name + ": the archive is empty");
  return summary;
}

Result<fs::path> FindCaptureFolder(const fs::path& dir, const std::string& archive_name) {
  if (fs::is_regular_file(dir / "intri.yml")) return dir;
  std::vector<fs::path> folders;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    const std::string n = e.path().filename().string();
    if (n.empty() || n[0] == '.' || n == "__MACOSX") continue;
    if (e.is_directory() && !e.is_symlink()) folders.push_back(e.path());
  }
  if (folders.size() == 1 && fs::is_regular_file(folders[0] / "intri.yml")) return folders[0];
  return InvalidArgument(archive_name +
                         ": no capture folder in it (intri.yml at its top, or in its only "
                         "top-level folder)");
}

}  // namespace mocap
