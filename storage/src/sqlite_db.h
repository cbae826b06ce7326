// Internal: a thin owner of one sqlite3 connection with a prepared-statement cache, a
// statement handle that resets itself, a write transaction guard, and the mapping of SQLite
// result codes onto Status. Not a public header.
#pragma once

#include <sqlite3.h>

#include <cstdint>
#include <memory>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

#include "jointlab/status.h"

#define ST_ASSIGN_OR_RETURN JL_ASSIGN_OR_RETURN

namespace jointlab::storage::internal {

/// A Status for SQLite result code `rc`, with `what` (the operation) and the connection's
/// message. BUSY/LOCKED, I/O, full disk -> kUnavailable; corrupt, not a database -> kInternal;
/// too big -> kInvalidArgument; constraint -> kFailedPrecondition; others -> kInternal.
Status SqliteStatus(int rc, sqlite3* db, const std::string& what);

class Db;

/// A cached prepared statement lent out by Db::Prepare. Binding errors are kept and reported
/// by the next Step. Reset (and bindings cleared) when the handle is destroyed.
class Query {
 public:
  Query(Query&& other) noexcept;
  Query& operator=(Query&&) = delete;
  Query(const Query&) = delete;
  Query& operator=(const Query&) = delete;
  ~Query();

  // Parameters are 1-based. Text is copied; BindBlobStatic does not copy, so the bytes must
  // outlive this handle (or the next Bind of that index).
  Query& Bind(int index, const std::string& text);
  Query& Bind(int index, double value);
  Query& Bind(int index, int64_t value);
  Query& Bind(int index, int value) { return Bind(index, static_cast<int64_t>(value)); }
  Query& BindNull(int index);
  Query& BindBlobStatic(int index, const void* bytes, size_t size);

  /// Steps once: true with a row, false when done.
  Result<bool> Step();
  /// Steps until done (for statements that return no row).
  Status Run();

  /// Column accessors for the current row (0-based). NULL text is "".
  std::string Text(int col) const;
  double Real(int col) const;
  int64_t Int(int col) const;
  bool IsNull(int col) const;
  /// The blob's bytes; (nullptr, 0) for an empty or NULL blob.
  std::pair<const void*, size_t> Blob(int col) const;

 private:
  friend class Db;
  Query(sqlite3_stmt* stmt, sqlite3* db, bool* in_use, const char* sql)
      : stmt_(stmt), db_(db), in_use_(in_use), sql_(sql) {}
  void Note(int rc, const char* what);

  sqlite3_stmt* stmt_;
  sqlite3* db_;
  bool* in_use_;  // a cached statement's lent-out flag; null for one of PrepareOnce
  const char* sql_;
  int bind_rc_ = SQLITE_OK;
  std::string bind_what_;
  bool owned_ = false;     // PrepareOnce: finalized with this handle
  std::string owned_sql_;  // ... and its SQL (sql_ points here)
};

/// One connection. Not thread-safe; not usable across fork.
class Db {
 public:
  /// Opens the file (flags: SQLITE_OPEN_READWRITE [| SQLITE_OPEN_CREATE]).
  static Result<std::unique_ptr<Db>> Open(const std::string& path, bool create);
  ~Db();
  Db(const Db&) = delete;
  Db& operator=(const Db&) = delete;

  /// The cached statement for `sql` (prepared on first use). The SQL must contain no values:
  /// they are bound. A statement can be lent out once at a time (else kInternal).
  Result<Query> Prepare(const std::string& sql);
  /// A statement for `sql` that is finalized with its handle, never cached: for queries of
  /// many shapes (a search's conditions), which would otherwise fill the cache.
  Result<Query> PrepareOnce(const std::string& sql);
  /// Runs SQL text without parameters, possibly several statements (pragmas, migrations).
  Status Exec(const std::string& sql);
  /// The first column of the single row of a parameterless query, as text (pragmas).
  Result<std::string> QueryText(const std::string& sql);
  /// The same as an integer (PRAGMA page_count, freelist_count).
  Result<int64_t> QueryInt(const std::string& sql);
  /// The statement stepped to its first row (kInternal when there is none).
  Result<Query> QueryOne(const std::string& sql);

  /// Number of rows changed by the last statement.
  int64_t Changes() const;
  /// True while no transaction is open.
  bool AutoCommit() const;
  sqlite3* raw() const { return db_; }

 private:
  explicit Db(sqlite3* db) : db_(db) {}
  struct Cached {
    sqlite3_stmt* stmt = nullptr;
    bool in_use = false;  // unordered_map elements do not move, so Query may point here
  };
  sqlite3* db_;
  std::unordered_map<std::string, Cached> cache_;
};

/// A write transaction (BEGIN IMMEDIATE, so the write lock is taken up front and waits under
/// the busy timeout). Rolled back on destruction unless committed.
class Txn {
 public:
  static Result<Txn> Begin(Db& db);
  Txn(Txn&& other) noexcept : db_(std::exchange(other.db_, nullptr)) {}
  Txn& operator=(Txn&&) = delete;
  Txn(const Txn&) = delete;
  Txn& operator=(const Txn&) = delete;
  ~Txn();
  Status Commit();

 private:
  explicit Txn(Db* db) : db_(db) {}
  Db* db_;
};

}  // namespace jointlab::storage::internal
