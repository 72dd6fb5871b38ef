// SHA-256 digests (OpenSSL's EVP), incrementally or of a whole file, as lower-case hex.
#pragma once

#include <filesystem>
#include <memory>
#include <string>

#include "model/status.h"

namespace mocap {

class Sha256 {
 public:
  Sha256();
  ~Sha256();
  Sha256(const Sha256&) = delete;
  Sha256& operator=(const Sha256&) = delete;

  void Update(const void* data, size_t size);
  void Update(const std::string& data) { Update(data.data(), data.size()); }
  // The digest of everything so far as 64 hex digits; the object may not be updated after.
  std::string HexDigest();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// The digest of the file at `path`.
Result<std::string> Sha256File(const std::filesystem::path& path);

}  // namespace mocap
