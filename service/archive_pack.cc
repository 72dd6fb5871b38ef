#include "service/archive_pack.h"

#include <archive.h>
#include <archive_entry.h>

#include <fstream>
#include <memory>
#include <vector>

namespace fs = std::filesystem;

namespace mocap {

Result<int64_t> PackFolder(const fs::path& dir, const fs::path& archive_path) {
  std::error_code ec;
  const fs::path root = fs::canonical(dir, ec);
  if (ec || !fs::is_directory(root)) return NotFound(dir.string() + ": not a folder");
  struct WriterDeleter {
    void operator()(archive* a) const { archive_write_free(a); }
  };
  std::unique_ptr<archive, WriterDeleter> a(archive_write_new());
  archive_write_add_filter_gzip(a.get());
  archive_write_set_format_pax_restricted(a.get());
  if (archive_write_open_filename(a.get(), archive_path.c_str()) != ARCHIVE_OK) {
    return Internal(archive_path.string() + ": " + archive_error_string(a.get()));
  }
  const fs::path top = root.filename();
  std::vector<fs::path> paths;
  for (auto it = fs::recursive_directory_iterator(
           root, fs::directory_options::follow_directory_symlink, ec);
       !ec && it != fs::end(it); it.increment(ec)) {
    if (it->path().filename().string().rfind('.', 0) == 0) {
      if (it->is_directory()) it.disable_recursion_pending();
      continue;
    }
    paths.push_back(it->path());
  }
  if (ec) return Internal(root.string() + ": " + ec.message());
  std::vector<char> buf(1 << 16);
  int64_t files = 0;
  auto add = [&](const fs::path& path, const std::string& name) -> Status {
    struct EntryDeleter {
      void operator()(archive_entry* e) const { archive_entry_free(e); }
    };
    std::unique_ptr<archive_entry, EntryDeleter> e(archive_entry_new());
    archive_entry_set_pathname(e.get(), name.c_str());
    const bool is_dir = fs::is_directory(path);
    archive_entry_set_filetype(e.get(), is_dir ? AE_IFDIR : AE_IFREG);
    archive_entry_set_perm(e.get(), is_dir ? 0755 : 0644);
    const int64_t size = is_dir ? 0 : static_cast<int64_t>(fs::file_size(path));
    archive_entry_set_size(e.get(), size);
    if (archive_write_header(a.get(), e.get()) != ARCHIVE_OK) {
      return Internal(name + ": " + archive_error_string(a.get()));
    }
    if (is_dir) return Status::Ok();
    std::ifstream in(path, std::ios::binary);
    if (!in) return NotFound(path.string() + ": cannot read");
    while (in) {
      in.read(buf.data(), static_cast<std::streamsize>(buf.size()));
      const auto n = in.gcount();
      if (n > 0 && archive_write_data(a.get(), buf.data(), static_cast<size_t>(n)) < 0) {
        return Internal(name + ": " + archive_error_string(a.get()));
      }
    }
    ++files;
    return Status::Ok();
  };
  MOCAP_RETURN_IF_ERROR(add(root, top.string()));
  for (const fs::path& p : paths) {
    MOCAP_RETURN_IF_ERROR(add(p, (top / p.lexically_relative(root)).generic_string()));
  }
  if (archive_write_close(a.get()) != ARCHIVE_OK) {
    return Internal(archive_path.string() + ": " + archive_error_string(a.get()));
  }
  return files;
}

}  // namespace mocap
