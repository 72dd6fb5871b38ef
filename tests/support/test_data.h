// Locating test inputs and tools: the third-party data folder, scratch directories, programs on
// PATH (for tests that run external checkers).
#pragma once

#include <filesystem>
#include <string>

namespace mocap::testing {

// The shared third-party data folder: $MOCAP_SHARED_DATA, else <source>/../shared/data.
// Empty if neither exists.
std::filesystem::path SharedDataDir();

// The path of `relative` inside the shared data folder, or empty if it is not there.
std::filesystem::path SharedDataFile(const std::string& relative);

// A fresh, empty directory for one test, removed by nothing (left for inspection under the
// build tree's tests/ folder).
std::filesystem::path ScratchDir(const std::string& name);

// The first executable file called `program` in a directory of $PATH, or empty.
std::filesystem::path FindOnPath(const std::string& program);

// `s` quoted for a POSIX shell command line ('...', with embedded quotes escaped).
std::string ShellQuote(const std::string& s);

}  // namespace mocap::testing

// Skips the current test with a message naming the missing shared file.
#define MOCAP_REQUIRE_SHARED_FILE(var, relative)                                   \
  const std::filesystem::path var = ::mocap::testing::SharedDataFile(relative);    \
  if (var.empty()) {                                                               \
    GTEST_SKIP() << "third-party data not found: " << (relative)                   \
                 << " (looked in $MOCAP_SHARED_DATA and <source>/../shared/data)"; \
  }
