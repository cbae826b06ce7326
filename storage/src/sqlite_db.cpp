#include "sqlite_db.h"

#include <cerrno>
#include <climits>

namespace jointlab::storage::internal {

Status SqliteStatus(int rc, sqlite3* db, const std::string& what) {
  std::string detail = sqlite3_errstr(rc);
  if (db != nullptr && sqlite3_errcode(db) == rc) detail = sqlite3_errmsg(db);
  std::string message = what + ": " + detail;
  // Out of space: say so. A file size limit (EFBIG) comes as a failed write, SQLITE_IOERR_WRITE;
  // a full disk as SQLITE_FULL.
  const int sys = db != nullptr ? sqlite3_system_errno(db) : 0;
  if ((rc & 0xff) == SQLITE_FULL || rc == SQLITE_IOERR_WRITE || rc == SQLITE_IOERR_FSYNC ||
      ((rc & 0xff) == SQLITE_IOERR && (sys == ENOSPC || sys == EFBIG || sys == EDQUOT)))
    message +=
        " (writing to the database failed: the disk or a quota may be full, or the file size "
        "limit reached; what is stored is kept; free space and retry)";
  switch (rc & 0xff) {
    case SQLITE_BUSY:
    case SQLITE_LOCKED:
      return Status(StatusCode::kUnavailable, message + " (database busy; retry later)");
    case SQLITE_IOERR:
    case SQLITE_FULL:
    case SQLITE_CANTOPEN:
    case SQLITE_READONLY:
    case SQLITE_PROTOCOL:
    case SQLITE_NOLFS:
    case SQLITE_PERM:
      return Status(StatusCode::kUnavailable, message);
    case SQLITE_TOOBIG:
      return Status(StatusCode::kInvalidArgument, message);
    case SQLITE_CONSTRAINT:
      return Status(StatusCode::kFailedPrecondition, message);
    case SQLITE_CORRUPT:
    case SQLITE_NOTADB:
      return Status(StatusCode::kInternal, message + " (the database file is damaged)");
    default:
      return Status(StatusCode::kInternal, message);
  }
}

// --- Query ------------------------------------------------------------------------------------

Query::Query(Query&& other) noexcept
    : stmt_(std::exchange(other.stmt_, nullptr)),
      db_(other.db_),
      in_use_(std::exchange(other.in_use_, nullptr)),
      sql_(other.sql_),
      bind_rc_(other.bind_rc_),
      bind_what_(std::move(other.bind_what_)),
      owned_(other.owned_),
      owned_sql_(std::move(other.owned_sql_)) {
  if (owned_) sql_ = owned_sql_.c_str();
}

Query::~Query() {
  if (stmt_ == nullptr) return;
  if (owned_) {
    sqlite3_finalize(stmt_);
    return;
  }
  sqlite3_reset(stmt_);
  sqlite3_clear_bindings(stmt_);
  if (in_use_ != nullptr) *in_use_ = false;
}

void Query::Note(int rc, const char* what) {
  if (rc != SQLITE_OK && bind_rc_ == SQLITE_OK) {
    bind_rc_ = rc;
    bind_what_ = what;
  }
}

Query& Query::Bind(int index, const std::string& text) {
  Note(sqlite3_bind_text64(stmt_, index, text.data(), text.size(), SQLITE_TRANSIENT, SQLITE_UTF8),
       "bind text");
  return *this;
}

Query& Query::Bind(int index, double value) {
  Note(sqlite3_bind_double(stmt_, index, value), "bind real");
  return *this;
}

Query& Query::Bind(int index, int64_t value) {
  Note(sqlite3_bind_int64(stmt_, index, static_cast<sqlite3_int64>(value)), "bind integer");
  return *this;
}

Query& Query::BindNull(int index) {
  Note(sqlite3_bind_null(stmt_, index), "bind null");
  return *this;
}

Query& Query::BindBlobStatic(int index, const void* bytes, size_t size) {
  // A null pointer would bind NULL, not an empty blob.
  if (size == 0) {
    Note(sqlite3_bind_zeroblob(stmt_, index, 0), "bind blob");
  } else {
    Note(sqlite3_bind_blob64(stmt_, index, bytes, size, SQLITE_STATIC), "bind blob");
  }
  return *this;
}

Result<bool> Query::Step() {
  if (bind_rc_ != SQLITE_OK) return SqliteStatus(bind_rc_, db_, bind_what_);
  const int rc = sqlite3_step(stmt_);
  if (rc == SQLITE_ROW) return true;
  if (rc == SQLITE_DONE) return false;
  return SqliteStatus(rc, db_, std::string("statement failed (") + sql_ + ")");
}

Status Query::Run() {
  for (;;) {
    Result<bool> row = Step();
    if (!row.ok()) return row.status();
    if (!*row) return Status::Ok();
  }
}

std::string Query::Text(int col) const {
  const unsigned char* p = sqlite3_column_text(stmt_, col);
  const int n = sqlite3_column_bytes(stmt_, col);
  if (p == nullptr || n <= 0) return {};
  return std::string(reinterpret_cast<const char*>(p), static_cast<size_t>(n));
}

double Query::Real(int col) const {
  return sqlite3_column_double(stmt_, col);
}

int64_t Query::Int(int col) const {
  return static_cast<int64_t>(sqlite3_column_int64(stmt_, col));
}

bool Query::IsNull(int col) const {
  return sqlite3_column_type(stmt_, col) == SQLITE_NULL;
}

std::pair<const void*, size_t> Query::Blob(int col) const {
  const void* p = sqlite3_column_blob(stmt_, col);
  const int n = sqlite3_column_bytes(stmt_, col);
  if (p == nullptr || n <= 0) return {nullptr, 0};
  return {p, static_cast<size_t>(n)};
}

// --- Db ---------------------------------------------------------------------------------------

Result<std::unique_ptr<Db>> Db::Open(const std::string& path, bool create) {
  sqlite3* raw = nullptr;
  int flags = SQLITE_OPEN_READWRITE | SQLITE_OPEN_NOMUTEX;
  if (create) flags |= SQLITE_OPEN_CREATE;
  const int rc = sqlite3_open_v2(path.c_str(), &raw, flags, nullptr);
  if (rc != SQLITE_OK) {
    Status st = SqliteStatus(rc, raw, "cannot open database " + path);
    if (!create && (rc & 0xff) == SQLITE_CANTOPEN) {
      st = Status(StatusCode::kNotFound, "database " + path + " not found or not openable");
    }
    sqlite3_close(raw);  // a handle is returned even on failure; closing nullptr is a no-op
    return st;
  }
  sqlite3_extended_result_codes(raw, 1);
  return std::unique_ptr<Db>(new Db(raw));
}

Db::~Db() {
  for (auto& entry : cache_) sqlite3_finalize(entry.second.stmt);
  cache_.clear();
  sqlite3_close(db_);
}

Result<Query> Db::PrepareOnce(const std::string& sql) {
  sqlite3_stmt* stmt = nullptr;
  const int rc =
      sqlite3_prepare_v3(db_, sql.c_str(), static_cast<int>(sql.size()), 0, &stmt, nullptr);
  if (rc != SQLITE_OK) return SqliteStatus(rc, db_, "cannot prepare (" + sql + ")");
  if (stmt == nullptr) return Status(StatusCode::kInternal, "empty statement (" + sql + ")");
  Query q(stmt, db_, nullptr, nullptr);
  q.owned_ = true;
  q.owned_sql_ = sql;
  q.sql_ = q.owned_sql_.c_str();
  return q;
}

Result<Query> Db::Prepare(const std::string& sql) {
  auto it = cache_.find(sql);
  if (it == cache_.end()) {
    sqlite3_stmt* stmt = nullptr;
    const int rc = sqlite3_prepare_v3(db_, sql.c_str(), static_cast<int>(sql.size()),
                                      SQLITE_PREPARE_PERSISTENT, &stmt, nullptr);
    if (rc != SQLITE_OK) return SqliteStatus(rc, db_, "cannot prepare (" + sql + ")");
    if (stmt == nullptr) return Status(StatusCode::kInternal, "empty statement (" + sql + ")");
    it = cache_.emplace(sql, Cached{stmt, false}).first;
  }
  Cached& c = it->second;
  if (c.in_use) {
    return Status(StatusCode::kInternal, "statement used twice at once (" + sql + ")");
  }
  c.in_use = true;
  return Query(c.stmt, db_, &c.in_use, it->first.c_str());
}

Status Db::Exec(const std::string& sql) {
  char* err = nullptr;
  const int rc = sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &err);
  if (rc != SQLITE_OK) {
    std::string detail = err != nullptr ? err : sqlite3_errstr(rc);
    sqlite3_free(err);
    Status st = SqliteStatus(rc, nullptr, "cannot execute SQL");
    return Status(st.code(), st.message() + " (" + detail + ")");
  }
  return Status::Ok();
}

Result<Query> Db::QueryOne(const std::string& sql) {
  Result<Query> q = Prepare(sql);
  if (!q.ok()) return q.status();
  Result<bool> row = q->Step();
  if (!row.ok()) return row.status();
  if (!*row) return Status(StatusCode::kInternal, "no row from (" + sql + ")");
  return std::move(*q);
}

Result<std::string> Db::QueryText(const std::string& sql) {
  Result<Query> q = QueryOne(sql);
  if (!q.ok()) return q.status();
  return q->Text(0);
}

Result<int64_t> Db::QueryInt(const std::string& sql) {
  Result<Query> q = QueryOne(sql);
  if (!q.ok()) return q.status();
  return q->Int(0);
}

int64_t Db::Changes() const {
  return static_cast<int64_t>(sqlite3_changes64(db_));
}

bool Db::AutoCommit() const {
  return sqlite3_get_autocommit(db_) != 0;
}

// --- Txn --------------------------------------------------------------------------------------

Result<Txn> Txn::Begin(Db& db) {
  Result<Query> q = db.Prepare("BEGIN IMMEDIATE");
  if (!q.ok()) return q.status();
  JL_RETURN_IF_ERROR(q->Run());
  return Txn(&db);
}

Txn::~Txn() {
  if (db_ == nullptr || db_->AutoCommit()) return;  // committed, or SQLite rolled back itself
  Result<Query> q = db_->Prepare("ROLLBACK");
  if (q.ok()) (void)q->Run();  // nothing better to do in a destructor; the next BEGIN tells
}

Status Txn::Commit() {
  Db* db = std::exchange(db_, nullptr);
  if (db == nullptr) return Status(StatusCode::kInternal, "commit of a finished transaction");
  Status st;
  {
    Result<Query> q = db->Prepare("COMMIT");
    st = q.ok() ? q->Run() : q.status();
  }
  if (!st.ok() && !db->AutoCommit()) {
    Result<Query> q = db->Prepare("ROLLBACK");
    if (q.ok()) (void)q->Run();
  }
  return st;
}

}  // namespace jointlab::storage::internal
