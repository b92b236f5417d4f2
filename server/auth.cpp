#include "server/auth.h"

#include <fstream>
#include <sstream>

#include "ingest/sha256.h"

namespace hazmap::server {

const char* RoleName(Role role) {
  switch (role) {
    case Role::kReader:
      return "reader";
    case Role::kUploader:
      return "uploader";
    case Role::kAdmin:
      return "admin";
  }
  return "unknown";
}

Result<Role> ParseRole(std::string_view name) {
  if (name == "reader") return Role::kReader;
  if (name == "uploader") return Role::kUploader;
  if (name == "admin") return Role::kAdmin;
  return InvalidArgument("unknown role '" + std::string(name) + "' (reader, uploader, admin)");
}

Result<TokenStore> TokenStore::Load(const std::filesystem::path& path) {
  std::ifstream in(path);
  if (!in) return NotFound("tokens file " + path.string() + " cannot be opened");
  std::ostringstream ss;
  ss << in.rdbuf();
  return Parse(ss.str(), path.string());
}

Result<TokenStore> TokenStore::Parse(const std::string& text, const std::string& name) {
  TokenStore store;
  std::istringstream in(text);
  std::string line;
  for (int line_no = 1; std::getline(in, line); ++line_no) {
    std::istringstream ls(line);
    std::string role_name, hash, who;
    if (!(ls >> role_name) || role_name[0] == '#') continue;
    const std::string at = name + " line " + std::to_string(line_no) + ": ";
    if (!(ls >> hash) || !ingest::IsSha256Hex(hash)) {
      return InvalidArgument(at +
                             "expected 'ROLE SHA256HEX [NAME]' with a lower-case sha256 of "
                             "the token (hazmapd --hash-token)");
    }
    Result<Role> role = ParseRole(role_name);
    if (!role.ok()) return InvalidArgument(at + role.status().message());
    ls >> who;
    store.by_hash_[hash] = {who.empty() ? role_name : who, *role};
  }
  return store;
}

TokenStore TokenStore::AllowAll() {
  TokenStore store;
  store.allow_all_ = true;
  return store;
}

Result<Principal> TokenStore::Authorize(std::string_view authorization, Role needed) const {
  if (allow_all_) return Principal{"anonymous", Role::kAdmin};
  constexpr std::string_view kBearer = "Bearer ";
  if (authorization.empty()) {
    return Status(StatusCode::kUnauthenticated,
                  "missing 'authorization: Bearer <token>' metadata (set HAZMAP_TOKEN)");
  }
  if (authorization.substr(0, kBearer.size()) != kBearer) {
    return Status(StatusCode::kUnauthenticated, "authorization metadata must be 'Bearer <token>'");
  }
  const auto it = by_hash_.find(ingest::Sha256Hex(authorization.substr(kBearer.size())));
  if (it == by_hash_.end()) return Status(StatusCode::kUnauthenticated, "unknown token");
  if (it->second.role < needed) {
    return Status(StatusCode::kPermissionDenied, "token '" + it->second.name + "' has role " +
                                                     RoleName(it->second.role) +
                                                     "; this call needs " + RoleName(needed));
  }
  return it->second;
}

}  // namespace hazmap::server
