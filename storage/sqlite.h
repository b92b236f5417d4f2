// A thin RAII wrapper over SQLite: a connection, prepared statements, and
// transactions. All errors come back as Status, with SQLite's message.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include "processing/core/status.h"

struct sqlite3;
struct sqlite3_stmt;

namespace hazmap::sqlite {

class Statement {
 public:
  Statement() = default;
  ~Statement();
  Statement(Statement&& other) noexcept;
  Statement& operator=(Statement&& other) noexcept;

  // Parameters are 1-based, as in SQLite.
  Statement& Bind(int index, int64_t value);
  Statement& Bind(int index, double value);
  Statement& Bind(int index, std::string_view value);
  Statement& BindNull(int index);
  Statement& BindOptional(int index, const std::optional<std::string>& value);

  // Steps once: true when a row is available, false when done.
  Result<bool> Step();
  // Runs to completion, discarding rows.
  Status Run();
  void Reset();

  int64_t Int(int column) const;
  double Double(int column) const;
  std::string Text(int column) const;
  bool IsNull(int column) const;

 private:
  friend class Database;
  Statement(sqlite3* db, sqlite3_stmt* stmt) : db_(db), stmt_(stmt) {}
  sqlite3* db_ = nullptr;
  sqlite3_stmt* stmt_ = nullptr;
  Status bind_error_;
};

class Database {
 public:
  // Opens (creating if needed) the file at `path`, or an in-memory database for
  // ":memory:". Enables foreign keys, and WAL with synchronous=FULL for files.
  static Result<Database> Open(const std::string& path);

  Database() = default;
  ~Database();
  Database(Database&& other) noexcept;
  Database& operator=(Database&& other) noexcept;

  Status Exec(std::string_view sql);
  Result<Statement> Prepare(std::string_view sql);
  int64_t Changes() const;
  int64_t LastInsertRowId() const;

  // Single-value helpers for schema checks and tests.
  Result<std::string> QueryText(std::string_view sql);

 private:
  explicit Database(sqlite3* db) : db_(db) {}
  sqlite3* db_ = nullptr;
};

// BEGIN IMMEDIATE on construction; ROLLBACK on destruction unless committed.
class Transaction {
 public:
  explicit Transaction(Database& db);
  ~Transaction();
  Transaction(const Transaction&) = delete;
  Transaction& operator=(const Transaction&) = delete;

  const Status& begin_status() const { return begin_; }
  Status Commit();

 private:
  Database& db_;
  Status begin_;
  bool done_ = false;
};

}  // namespace hazmap::sqlite

// Declares `var`, a Statement prepared by `expr`, or returns its error.
#define HAZMAP_ASSIGN_STMT(var, expr)                   \
  auto var##_result = (expr);                           \
  if (!var##_result.ok()) return var##_result.status(); \
  ::hazmap::sqlite::Statement& var = *var##_result
