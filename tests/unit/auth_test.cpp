#include <gtest/gtest.h>

#include <cmath>
#include <stdexcept>
#include <vector>

#include "ingest/sha256.h"
#include "server/auth.h"
#include "server/call_guard.h"
#include "server/config.h"
#include "storage/files.h"
#include "tests/support/test_support.h"

namespace hazmap::server {
namespace {

TEST(TokenStore, RolesAndCodes) {
  const std::string text = "# role hash name\nreader " + ingest::Sha256Hex("r-token") +
                           " ro\nuploader " + ingest::Sha256Hex("u-token") + " rig\nadmin " +
                           ingest::Sha256Hex("a-token") + "\n";
  auto store = TokenStore::Parse(text, "tokens");
  ASSERT_TRUE(store.ok()) << store.status().ToString();
  EXPECT_EQ(store->Authorize("", Role::kReader).status().code(), StatusCode::kUnauthenticated);
  EXPECT_EQ(store->Authorize("Bearer nope", Role::kReader).status().code(),
            StatusCode::kUnauthenticated);
  EXPECT_EQ(store->Authorize("Basic r-token", Role::kReader).status().code(),
            StatusCode::kUnauthenticated);
  EXPECT_TRUE(store->Authorize("Bearer r-token", Role::kReader).ok());
  EXPECT_EQ(store->Authorize("Bearer r-token", Role::kUploader).status().code(),
            StatusCode::kPermissionDenied);
  EXPECT_EQ(store->Authorize("Bearer u-token", Role::kUploader)->name, "rig");
  EXPECT_EQ(store->Authorize("Bearer u-token", Role::kAdmin).status().code(),
            StatusCode::kPermissionDenied);
  EXPECT_TRUE(store->Authorize("Bearer a-token", Role::kAdmin).ok());
}

TEST(TokenStore, BadLinesAreNamed) {
  auto bad = TokenStore::Parse("reader notahash\n", "tokens.txt");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("tokens.txt line 1"), std::string::npos);
  auto role = TokenStore::Parse("root " + ingest::Sha256Hex("x") + "\n", "tokens.txt");
  EXPECT_NE(role.status().message().find("unknown role 'root'"), std::string::npos);
}

TEST(Config, InsecureOnlyOnLoopback) {
  ServerConfig c;
  c.core.data_dir = "/tmp/x";
  c.insecure_no_auth = true;
  c.listen = "0.0.0.0:50051";
  EXPECT_EQ(ValidateConfig(c).code(), StatusCode::kInvalidArgument);
  c.listen = "127.0.0.1:0";
  EXPECT_TRUE(ValidateConfig(c).ok());
  c.insecure_no_auth = false;
  EXPECT_EQ(ValidateConfig(c).code(), StatusCode::kInvalidArgument);  // no tokens file
  c.tokens_file = "t";
  c.tls_cert = "cert.pem";
  EXPECT_EQ(ValidateConfig(c).code(), StatusCode::kInvalidArgument);  // cert without key
}

TEST(Config, CountsAndLimitsMustBePositive) {
  ServerConfig good;
  good.core.data_dir = "/tmp/x";
  good.insecure_no_auth = true;
  ASSERT_TRUE(ValidateConfig(good).ok());
  for (auto spoil :
       std::vector<void (*)(ServerConfig&)>{[](ServerConfig& c) { c.processing_threads = -2; },
                                            [](ServerConfig& c) { c.core.queue_capacity = 0; },
                                            [](ServerConfig& c) { c.core.map_cache_size = 0; },
                                            [](ServerConfig& c) { c.core.max_result_points = 0; },
                                            [](ServerConfig& c) { c.shutdown_grace_s = NAN; }}) {
    ServerConfig c = good;
    spoil(c);
    EXPECT_EQ(ValidateConfig(c).code(), StatusCode::kInvalidArgument);
  }
}

TEST(CallGuard, AnExceptionFailsTheCallAsInternal) {
  EXPECT_TRUE(StatusOfCall([] { return Status::Ok(); }).ok());
  EXPECT_EQ(StatusOfCall([] { return NotFound("x"); }).code(), StatusCode::kNotFound);
  const Status thrown = StatusOfCall([]() -> Status { throw std::out_of_range("vector::at"); });
  EXPECT_EQ(thrown.code(), StatusCode::kInternal);
  EXPECT_NE(thrown.message().find("vector::at"), std::string::npos) << thrown.message();
  EXPECT_EQ(StatusOfCall([]() -> Status { throw 7; }).code(), StatusCode::kInternal);
}

TEST(ServerConfig, TheExampleFileReadsAndBadKeysAndTypesAreNamed) {
  ServerConfig c;
  const Status example = ApplyConfigFile(HAZMAP_EXAMPLE_CONFIG, c);
  ASSERT_TRUE(example.ok()) << example.ToString();
  EXPECT_EQ(c.core.data_dir, "/var/lib/hazmap");
  EXPECT_EQ(c.log_format, "json");
  EXPECT_EQ(c.core.max_upload_bytes, uint64_t{274877906944});
  EXPECT_EQ(c.core.map_cache_size, 4u);
  EXPECT_EQ(c.core.process.accumulate.voxel_size_m, 0.02);

  test::TempDir dir;
  auto refused = [&](const std::string& text) {
    const std::filesystem::path path = dir.path() / "config.json";
    EXPECT_TRUE(storage::WriteFileAtomic(path, text).ok());
    ServerConfig d;
    const Status s = ApplyConfigFile(path.string(), d);
    EXPECT_EQ(s.code(), StatusCode::kInvalidArgument) << text;
    return s.message();
  };
  EXPECT_NE(refused(R"({"workerz": 2})").find("unknown key 'workerz'"), std::string::npos);
  EXPECT_NE(refused(R"({"workers": "two"})").find("'workers' must be an integer"),
            std::string::npos);
  EXPECT_NE(
      refused(R"({"max_upload_bytes": -1})").find("'max_upload_bytes' must be an integer >= 0"),
      std::string::npos);
  EXPECT_NE(refused(R"({"listen": 50051})").find("'listen' must be a string"), std::string::npos);
  EXPECT_NE(refused("[]").find("must be a JSON object"), std::string::npos);
}

}  // namespace
}  // namespace hazmap::server
