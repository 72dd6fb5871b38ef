// Packing a capture folder into a .tar.gz (libarchive) for upload.
#pragma once

#include <cstdint>
#include <filesystem>

#include "model/status.h"

namespace mocap {

// Writes the files and folders under `dir` into the gzip-compressed tar `archive`, named
// relative to `dir`'s parent (so the archive holds one top-level folder). Symbolic links are
// followed; hidden entries (starting with '.') are left out.
Result<int64_t> PackFolder(const std::filesystem::path& dir, const std::filesystem::path& archive);

}  // namespace mocap
