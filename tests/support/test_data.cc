#include "tests/support/test_data.h"

#include <unistd.h>

#include <cstdlib>
#include <sstream>
#include <system_error>

namespace mocap::testing {

std::filesystem::path SharedDataDir() {
  namespace fs = std::filesystem;
  if (const char* env = std::getenv("MOCAP_SHARED_DATA"); env != nullptr && *env != '\0') {
    if (fs::is_directory(env)) return fs::path(env);
  }
  if (const char* src = std::getenv("MOCAP_SOURCE_DIR"); src != nullptr && *src != '\0') {
    const fs::path p = fs::path(src) / ".." / "shared" / "data";
    if (fs::is_directory(p)) return fs::weakly_canonical(p);
  }
  const fs::path p = fs::path(MOCAP_SOURCE_DIR_DEFAULT) / ".." / "shared" / "data";
  if (fs::is_directory(p)) return fs::weakly_canonical(p);
  return {};
}

std::filesystem::path SharedDataFile(const std::string& relative) {
  const std::filesystem::path dir = SharedDataDir();
  if (dir.empty()) return {};
  const std::filesystem::path p = dir / relative;
  return std::filesystem::exists(p) ? p : std::filesystem::path();
}

std::filesystem::path ScratchDir(const std::string& name) {
  namespace fs = std::filesystem;
  const fs::path p = fs::current_path() / "scratch" / name;
  std::error_code ec;
  fs::remove_all(p, ec);
  fs::create_directories(p);
  return p;
}

std::filesystem::path FindOnPath(const std::string& program) {
  const char* env = std::getenv("PATH");
  if (env == nullptr) return {};
  std::stringstream dirs(env);
  std::string d;
  while (std::getline(dirs, d, ':')) {
    std::error_code ec;
    const std::filesystem::path candidate = std::filesystem::path(d.empty() ? "." : d) / program;
    if (std::filesystem::is_regular_file(candidate, ec) && access(candidate.c_str(), X_OK) == 0) {
      return candidate;
    }
  }
  return {};
}

std::string ShellQuote(const std::string& s) {
  std::string out = "'";
  for (char c : s) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return out + "'";
}

}  // namespace mocap::testing
