// Bearer-token authentication: a tokens file maps sha256(token) to a role.
// Only hashes are stored; the server never sees a token at rest.
#pragma once

#include <filesystem>
#include <map>
#include <string>
#include <string_view>

#include "processing/core/status.h"

namespace hazmap::server {

// Ordered: each role may do what the roles before it may.
enum class Role { kReader = 0, kUploader = 1, kAdmin = 2 };

const char* RoleName(Role role);
Result<Role> ParseRole(std::string_view name);

struct Principal {
  std::string name;
  Role role = Role::kReader;
};

class TokenStore {
 public:
  // Lines "ROLE SHA256HEX [NAME]", '#' comments. Errors name the line.
  static Result<TokenStore> Load(const std::filesystem::path& path);
  static Result<TokenStore> Parse(const std::string& text, const std::string& name);
  // --insecure-no-auth: everybody is admin.
  static TokenStore AllowAll();

  // `authorization` is the metadata value ("Bearer <token>"), empty if absent.
  // UNAUTHENTICATED when missing or unknown; PERMISSION_DENIED when the role is
  // too low for `needed`.
  Result<Principal> Authorize(std::string_view authorization, Role needed) const;

 private:
  bool allow_all_ = false;
  std::map<std::string, Principal> by_hash_;
};

}  // namespace hazmap::server
