# storage: the job and result store. Callers see the abstract Store (store.h) and the factory
# of its SQLite implementation (sqlite_store.h); SQLite itself stays private.
jl_require_pkg(SQLITE3 sqlite3 libsqlite3-dev GLOBAL)  # the integration tests lock a database
jl_require_pkg(LIBPQ libpq libpq-dev)

add_library(jointlab_storage STATIC
  src/codec.cpp
  src/job_query.cpp
  src/chunks.cpp
  src/lifecycle.cpp
  src/migrations.cpp
  src/records.cpp
  src/sqlite_db.cpp
  src/sqlite_results.cpp
  src/sqlite_store.cpp
  src/pg_results.cpp
  src/pg_schema.cpp
  src/pg_store.cpp
)
target_include_directories(jointlab_storage PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(jointlab_storage PUBLIC jointlab_common PRIVATE PkgConfig::SQLITE3 PkgConfig::LIBPQ
                                                             nlohmann_json::nlohmann_json)
