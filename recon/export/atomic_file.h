// Files that are whole or absent: written under a temporary name in the destination's folder,
// flushed to disk, then renamed over the destination. A reader, or a run that is killed, sees
// either the old file or the new one, never a part of either (rename within one file system is
// atomic on POSIX).
#pragma once

#include <filesystem>
#include <string>

#include "model/status.h"

namespace mocap {

// A fresh temporary name next to `path`: path + ".tmp-<pid>-<n>", n counting up within the
// process, so that concurrent writers of one destination never share a temporary.
std::filesystem::path TemporaryPathFor(const std::filesystem::path& path);

// Writes `bytes` to TemporaryPathFor(path), flushes and fsyncs it, renames it over `path` and
// fsyncs the folder. On any failure the temporary is removed, `path` is left as it was, and the
// error names `path`.
Status WriteFileAtomically(const std::filesystem::path& path, const std::string& bytes);

// For writers that must write a file themselves (e.g. WriteGlb): fsyncs `tmp`, renames it over
// `path` and fsyncs the folder. `tmp` must be in `path`'s folder (so the rename is atomic). On
// failure `tmp` is removed and the error names `path`.
Status ReplaceAtomically(const std::filesystem::path& tmp, const std::filesystem::path& path);

}  // namespace mocap
