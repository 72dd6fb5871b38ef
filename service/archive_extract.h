// Extraction of an uploaded capture archive (.tar, .tar.gz, .zip) with libarchive, under rules
// that keep every entry inside the destination folder:
//   - entry names must be relative, without `..` components, and not empty;
//   - a symbolic link's target must be relative and without `..` (it can only point down), and
//     nothing is ever written through a link;
//   - a hard link must name an entry extracted before it;
//   - only files, folders and links are allowed (no devices, FIFOs or sockets);
//   - the entry count and the sum of extracted bytes are limited (archive bombs).
// A violation or a corrupt archive stops the extraction with an error naming the archive and the
// entry; the caller removes the partial folder.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>

#include "model/status.h"

namespace mocap {

enum class ArchiveFormat { kAuto, kTar, kTarGz, kZip };

struct ExtractOptions {
  ArchiveFormat format = ArchiveFormat::kAuto;      // expected format, default detected
  int64_t max_bytes = int64_t{16} << 30;            // sum of file sizes (bytes), default 16 GiB
  int max_entries = 200000;                         // entries, default 200000
  std::string name;  // the archive's name in messages, default its path
};

struct ExtractSummary {
  int files = 0;      // regular files written
  int folders = 0;
  int links = 0;
  int64_t bytes = 0;  // of the files
};

// Extracts `archive` into the existing empty folder `dest`.
Result<ExtractSummary> ExtractArchive(const std::filesystem::path& archive,
                                      const std::filesystem::path& dest,
                                      const ExtractOptions& options);

// The capture folder inside an extracted archive: `dir` itself if it holds intri.yml, else its
// only sub-folder (besides hidden ones and __MACOSX) if that holds intri.yml.
Result<std::filesystem::path> FindCaptureFolder(const std::filesystem::path& dir,
                                                const std::string& archive_name);

}  // namespace mocap
