// Store connections for the request threads: one per request in flight, kept for reuse.
#pragma once

#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "jointlab/status.h"
#include "jointlab/storage/pg_store.h"
#include "jointlab/storage/sqlite_store.h"
#include "jointlab/storage/store.h"

namespace jointlab::api {

/// A pool of SQLite store connections to one database (thread-safe).
class StorePool {
 public:
  explicit StorePool(std::string path) : path_(std::move(path)) {}

  /// A connection on loan: returned to the pool when the lease ends.
  class Lease {
   public:
    Lease(StorePool* pool, std::unique_ptr<storage::Store> s) : pool_(pool), s_(std::move(s)) {}
    Lease(Lease&&) = default;
    ~Lease() {
      if (s_) pool_->Release(std::move(s_));
    }
    storage::Store* operator->() { return s_.get(); }
    storage::Store& operator*() { return *s_; }

   private:
    StorePool* pool_;
    std::unique_ptr<storage::Store> s_;
  };

  /// A free connection, or a new one (opening, and on first use migrating, the database).
  Result<Lease> Acquire() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (!free_.empty()) {
        std::unique_ptr<storage::Store> s = std::move(free_.back());
        free_.pop_back();
        return Lease(this, std::move(s));
      }
    }
    auto s = storage::OpenStore(path_, PoolOptions());
    if (!s.ok()) return s.status();
    return Lease(this, std::move(*s));
  }

  /// How a pool connection is opened: a small page cache, since up to 64 of them live in the
  /// server (with SQLite's default of 2 MiB each, the server grew by 22 MB over the first
  /// 40 minutes of an hour's soak as the caches filled).
  static storage::SqliteOptions PoolOptions() {
    storage::SqliteOptions o;
    o.cache_kib = 256;
    return o;
  }

 private:
  void Release(std::unique_ptr<storage::Store> s) {
    std::lock_guard<std::mutex> lock(mu_);
    if (free_.size() < 64) free_.push_back(std::move(s));
  }

  std::string path_;
  std::mutex mu_;
  std::vector<std::unique_ptr<storage::Store>> free_;
};

}  // namespace jointlab::api
