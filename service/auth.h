// Bearer tokens mapped to tenants, read from a tokens file:
//
//   # comment
//   <token> <tenant>
//
// one pair a line, separated by white space. A token is 16 to 256 printable, non-space ASCII
// characters; a tenant name is 1 to 64 of [A-Za-z0-9_.-]. A token may appear once.
#pragma once

#include <filesystem>
#include <map>
#include <string>

#include "model/status.h"

namespace mocap {

class TokenTable {
 public:
  // Parses the tokens file; errors name the file and the line.
  static Result<TokenTable> Read(const std::filesystem::path& path);
  // Parses the contents of a tokens file; `source` names it in errors.
  static Result<TokenTable> Parse(const std::string& text, const std::string& source);
  // One token for one tenant (for a server that is given no file: see ServerOptions).
  static Result<TokenTable> Single(const std::string& token, const std::string& tenant);

  // The tenant of the `authorization` header value "Bearer <token>"; Unauthenticated when the
  // header is missing, malformed or names no known token.
  Result<std::string> Authenticate(const std::string& authorization) const;
  size_t size() const { return tenants_.size(); }

 private:
  std::map<std::string, std::string> tenants_;  // token -> tenant
};

// Checks a tenant name: 1 to 64 characters of [A-Za-z0-9_.-].
Status ValidateTenantName(const std::string& tenant);

}  // namespace mocap
