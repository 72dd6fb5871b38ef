#include "service/auth.h"

#include <fstream>
#include <sstream>

namespace mocap {
namespace {

Status ValidateToken(const std::string& token) {
  if (token.size() < 16 || token.size() > 256) {
    return InvalidArgument("a token must have 16 to 256 characters, this one has " +
                           std::to_string(token.size()));
  }
  for (unsigned char c : token) {
    if (c <= ' ' || c > '~') return InvalidArgument("a token may hold printable ASCII only");
  }
  return Status::Ok();
}

// Compares in time independent of where the strings differ, so that response times do not tell
// how much of a guessed token was right.
bool ConstantTimeEquals(const std::string& a, const std::string& b) {
  if (a.size() != b.size()) return false;
  unsigned char diff = 0;
  for (size_t i = 0; i < a.size(); ++i) diff |= static_cast<unsigned char>(a[i] ^ b[i]);
  return diff == 0;
}

}  // namespace

Status ValidateTenantName(const std::string& tenant) {
  if (tenant.empty() || tenant.size() > 64) {
    return InvalidArgument("tenant name '" + tenant + "' must have 1 to 64 characters");
  }
  for (char c : tenant) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '_' || c == '.' || c == '-';
    if (!ok) return InvalidArgument("tenant name '" + tenant + "' may hold [A-Za-z0-9_.-] only");
  }
  return Status::Ok();
}

Result<TokenTable> TokenTable::Parse(const std::string& text, const std::string& source) {
  TokenTable table;
  std::istringstream in(text);
  std::string line;
  int number = 0;
  while (std::getline(in, line)) {
    ++number;
    const std::string where = source + ": line " + std::to_string(number);
    const size_t hash = line.find('#');
    if (hash != std::string::npos) line.resize(hash);
    std::istringstream fields(line);
    std::string token, tenant, extra;
    if (!(fields >> token)) continue;
    if (!(fields >> tenant)) return InvalidArgument(where + ": expected '<token> <tenant>'");
    if (fields >> extra) return InvalidArgument(where + ": unexpected '" + extra + "'");
    Status s = ValidateToken(token);
    if (!s.ok()) return s.WithContext(where);
    s = ValidateTenantName(tenant);
    if (!s.ok()) return s.WithContext(where);
    if (!table.tenants_.emplace(token, tenant).second) {
      return InvalidArgument(where + ": this token is already given on an earlier line");
    }
  }
  if (table.tenants_.empty()) return InvalidArgument(source + ": no tokens");
  return table;
}

Result<TokenTable> TokenTable::Read(const std::filesystem::path& path) {
  std::ifstream in(path);
  if (!in) return NotFound(path.string() + ": cannot open the tokens file");
  std::stringstream ss;
  ss << in.rdbuf();
  return Parse(ss.str(), path.string());
}

Result<TokenTable> TokenTable::Single(const std::string& token, const std::string& tenant) {
  MOCAP_RETURN_IF_ERROR(ValidateToken(token));
  MOCAP_RETURN_IF_ERROR(ValidateTenantName(tenant));
  TokenTable table;
  table.tenants_.emplace(token, tenant);
  return table;
}

Result<std::string> TokenTable::Authenticate(const std::string& authorization) const {
  static const std::string kPrefix = "Bearer ";
  if (authorization.empty()) {
    return Status(StatusCode::kUnauthenticated,
                  "missing 'authorization: Bearer <token>' metadata");
  }
  if (authorization.compare(0, kPrefix.size(), kPrefix) != 0) {
    return Status(StatusCode::kUnauthenticated,
                  "the authorization metadata must be 'Bearer <token>'");
  }
  const std::string token = authorization.substr(kPrefix.size());
  const std::string* found = nullptr;
  // Every entry is compared, so the time taken does not depend on which one matches.
  for (const auto& [known, tenant] : tenants_) {
    if (ConstantTimeEquals(known, token)) found = &tenant;
  }
  if (found == nullptr) return Status(StatusCode::kUnauthenticated, "unknown token");
  return *found;
}

}  // namespace mocap
