// Internal: the PostgreSQL store's connection layer (libpq): bound parameters, text results
// (bytea as hex), SQLSTATEs as Status codes, transactions. Not a public header.
#pragma once

#include <libpq-fe.h>
#include <poll.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

#include "jointlab/status.h"

namespace jointlab::storage::pg {

// --- Parameters and results ------------------------------------------------------------------

struct Param {
  std::string text;
  bool null = false;
  const void* bytes = nullptr;  // a binary (bytea) parameter when set
  size_t size = 0;
};

inline Param P(const std::string& s) {
  return Param{s};
}
inline Param P(const char* s) {
  return Param{s};
}
inline Param P(int64_t v) {
  return Param{std::to_string(v)};
}
inline Param P(int v) {
  return Param{std::to_string(v)};
}
inline Param P(double v) {
  if (std::isnan(v)) return Param{"NaN"};
  if (std::isinf(v)) return Param{v > 0 ? "Infinity" : "-Infinity"};
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return Param{buf};
}
inline Param Null() {
  Param p;
  p.null = true;
  return p;
}
inline Param Bytes(const void* p, size_t n) {
  Param x;
  x.bytes = p == nullptr ? "" : p;
  x.size = n;
  return x;
}

// SQLSTATE classes to Status codes.
inline StatusCode CodeOf(const char* sqlstate) {
  const std::string s = sqlstate ? sqlstate : "";
  if (s.rfind("08", 0) == 0 || s.rfind("53", 0) == 0 || s.rfind("57", 0) == 0 || s == "40001" ||
      s == "40P01" || s == "55P03")
    return StatusCode::kUnavailable;  // connection, resources, cancelled, conflicts: retry
  if (s.rfind("23", 0) == 0) return StatusCode::kFailedPrecondition;  // a constraint
  if (s.rfind("22", 0) == 0) return StatusCode::kInvalidArgument;     // bad data
  return StatusCode::kInternal;
}

class Res {
 public:
  Res() = default;
  explicit Res(PGresult* r) : r_(r) {}
  Res(Res&& o) noexcept : r_(std::exchange(o.r_, nullptr)) {}
  Res& operator=(Res&& o) noexcept {
    if (this != &o) {
      if (r_) PQclear(r_);
      r_ = std::exchange(o.r_, nullptr);
    }
    return *this;
  }
  ~Res() {
    if (r_) PQclear(r_);
  }
  PGresult* get() const { return r_; }
  int Rows() const { return r_ ? PQntuples(r_) : 0; }
  bool IsNull(int row, int col) const { return PQgetisnull(r_, row, col) != 0; }
  std::string Text(int row, int col) const {
    return std::string(PQgetvalue(r_, row, col), static_cast<size_t>(PQgetlength(r_, row, col)));
  }
  int64_t Int(int row, int col) const {
    return IsNull(row, col) ? 0 : std::strtoll(PQgetvalue(r_, row, col), nullptr, 10);
  }
  double Real(int row, int col) const {
    return IsNull(row, col) ? 0.0 : std::strtod(PQgetvalue(r_, row, col), nullptr);
  }
  bool Bool(int row, int col) const { return PQgetvalue(r_, row, col)[0] == 't'; }
  // A bytea column (text format: \x followed by hex digits).
  std::vector<uint8_t> Blob(int row, int col) const {
    size_t n = 0;
    unsigned char* p =
        PQunescapeBytea(reinterpret_cast<const unsigned char*>(PQgetvalue(r_, row, col)), &n);
    std::vector<uint8_t> out;
    if (p) {
      out.assign(p, p + n);
      PQfreemem(p);
    }
    return out;
  }
  int64_t Affected() const {
    const char* n = PQcmdTuples(r_);
    return n && *n ? std::strtoll(n, nullptr, 10) : 0;
  }

 private:
  PGresult* r_ = nullptr;
};

class Conn {
 public:
  explicit Conn(PGconn* c) : c_(c) {}
  ~Conn() {
    if (c_) PQfinish(c_);
  }
  Conn(const Conn&) = delete;
  Conn& operator=(const Conn&) = delete;
  PGconn* raw() { return c_; }
  void Leak() { c_ = nullptr; }

  /// Statements run again on every new session (the SETs made at open) after a reconnect.
  void SetSessionSetup(std::string sql) { setup_ = std::move(sql); }
  /// How many times the session was re-established (LISTEN and prepared statements are lost).
  int Generation() const { return generation_; }

  /// A connection the server dropped (a restart, a failover, pg_terminate_backend) is reset
  /// before a statement is sent on it, never reused broken: outside a transaction, the
  /// server's end is read first (non-blocking), and a dead session is replaced by a new one
  /// (its setup statements run again, prepared statements forgotten). Inside a transaction a
  /// dead session fails its statement (the transaction is lost; the caller sees kUnavailable
  /// and retries) and is replaced at the next statement.
  Status EnsureConnected() {
    if (!c_) return Status(StatusCode::kUnavailable, "PostgreSQL: no connection");
    bool dropped = false;
    if (PQstatus(c_) == CONNECTION_OK && PQtransactionStatus(c_) == PQTRANS_IDLE) {
      // What the server sent while we were idle (a FATAL, then its end; or notifications):
      // read while there is something to read, a few times (one read may take the FATAL and
      // leave the end for the next).
      for (int i = 0; i < 8; ++i) {
        pollfd p = {PQsocket(c_), POLLIN, 0};
        if (::poll(&p, 1, 0) <= 0) break;
        if (PQconsumeInput(c_) == 0) {
          dropped = true;
          break;
        }
        if ((p.revents & (POLLHUP | POLLERR)) != 0) {
          dropped = PQconsumeInput(c_) == 0;
          break;
        }
      }
    }
    if (PQstatus(c_) == CONNECTION_OK && !dropped) return Status::Ok();
    prepared_.clear();
    PQreset(c_);
    if (PQstatus(c_) != CONNECTION_OK) {
      std::string msg = PQerrorMessage(c_);
      while (!msg.empty() && (msg.back() == '\n' || msg.back() == ' ')) msg.pop_back();
      return Status(StatusCode::kUnavailable, "PostgreSQL: reconnecting failed: " + msg);
    }
    ++generation_;
    if (!setup_.empty()) {
      Res r(PQexec(c_, setup_.c_str()));
      if (!r.get() || PQresultStatus(r.get()) != PGRES_COMMAND_OK)
        return Status(StatusCode::kUnavailable, "PostgreSQL: the new session's setup failed");
    }
    return Status::Ok();
  }

  // One statement with bound parameters ($1, $2, ...); text results.
  Result<Res> Exec(const std::string& sql, const std::vector<Param>& ps = {}) {
    JL_RETURN_IF_ERROR(EnsureConnected());
    std::vector<const char*> values(ps.size());
    std::vector<int> lengths(ps.size()), formats(ps.size());
    for (size_t i = 0; i < ps.size(); ++i) {
      if (ps[i].null) {
        values[i] = nullptr;
      } else if (ps[i].bytes) {
        values[i] = static_cast<const char*>(ps[i].bytes);
        lengths[i] = static_cast<int>(ps[i].size);
        formats[i] = 1;
      } else {
        values[i] = ps[i].text.c_str();
      }
    }
    const int n = static_cast<int>(ps.size());
    Res prepare_error;
    const std::string* name = Prepared(sql, n, prepare_error);
    if (prepare_error.get()) return Check(std::move(prepare_error), sql);
    Res r(name ? PQexecPrepared(c_, name->c_str(), n, values.data(), lengths.data(), formats.data(),
                                0)
               : PQexecParams(c_, sql.c_str(), n, nullptr, values.data(), lengths.data(),
                              formats.data(), 0));
    return Check(std::move(r), sql);
  }

  // Several statements without parameters (migrations).
  Status ExecScript(const std::string& sql) {
    JL_RETURN_IF_ERROR(EnsureConnected());
    auto r = Check(Res(PQexec(c_, sql.c_str())), sql.substr(0, 60));
    return r.ok() ? Status::Ok() : r.status();
  }

 private:
  // Statements are parsed and planned once per connection: each SQL text is prepared at its
  // first use (protocol-level, not transactional) and executed by name after; past
  // kMaxPrepared texts they are sent unprepared. A text that fails to prepare (a syntax error,
  // an aborted transaction) gives that failure in `error` and is not kept.
  static constexpr size_t kMaxPrepared = 256;
  const std::string* Prepared(const std::string& sql, int n, Res& error) {
    const auto it = prepared_.find(sql);
    if (it != prepared_.end()) return &it->second;
    if (prepared_.size() >= kMaxPrepared) return nullptr;
    std::string name = "jl_" + std::to_string(prepared_.size());
    Res p(PQprepare(c_, name.c_str(), sql.c_str(), n, nullptr));
    if (!p.get() || PQresultStatus(p.get()) != PGRES_COMMAND_OK) {
      error = std::move(p);
      if (!error.get()) error = Res(PQmakeEmptyPGresult(c_, PGRES_FATAL_ERROR));
      return nullptr;
    }
    return &prepared_.emplace(sql, std::move(name)).first->second;
  }

  Result<Res> Check(Res r, const std::string& sql) {
    PGresult* raw = r.get();
    const ExecStatusType st = raw ? PQresultStatus(raw) : PGRES_FATAL_ERROR;
    if (st == PGRES_COMMAND_OK || st == PGRES_TUPLES_OK) return r;
    const char* state = raw ? PQresultErrorField(raw, PG_DIAG_SQLSTATE) : nullptr;
    std::string msg = raw ? PQresultErrorMessage(raw) : PQerrorMessage(c_);
    while (!msg.empty() && (msg.back() == '\n' || msg.back() == ' ')) msg.pop_back();
    StatusCode code = CodeOf(state);
    if (PQstatus(c_) != CONNECTION_OK) code = StatusCode::kUnavailable;
    return Status(code, "PostgreSQL: " + msg +
                            (code == StatusCode::kInternal ? " (in: " + sql.substr(0, 80) + ")"
                                                           : std::string()));
  }
  PGconn* c_;
  std::unordered_map<std::string, std::string> prepared_;  // SQL text -> statement name
  std::string setup_;                                      // see SetSessionSetup
  int generation_ = 0;                                     // see Generation
};

class Txn {
 public:
  static Result<Txn> Begin(Conn& c) {
    auto r = c.Exec("BEGIN");
    if (!r.ok()) return r.status();
    return Txn(c);
  }
  Txn(Txn&& o) noexcept : c_(o.c_), open_(std::exchange(o.open_, false)) {}
  ~Txn() {
    if (open_) (void)c_->Exec("ROLLBACK");
  }
  Status Commit() {
    open_ = false;
    auto r = c_->Exec("COMMIT");
    return r.ok() ? Status::Ok() : r.status();
  }

 private:
  explicit Txn(Conn& c) : c_(&c) {}
  Conn* c_;
  bool open_ = true;
};

#define PG_ASSIGN_OR_RETURN JL_ASSIGN_OR_RETURN

}  // namespace jointlab::storage::pg
