// The URL of the test PostgreSQL cluster that ctest starts (tests/support/pg_cluster.sh writes
// it to $JOINTLAB_TEST_PG_DIR/url), for the store tests and the scale-out tests alike.
#pragma once

#include <cstdlib>
#include <fstream>
#include <string>

namespace jltest_support {

/// "postgresql://USER@127.0.0.1:PORT/postgres", or "" when no cluster is configured.
inline std::string PgClusterUrl() {
  const char* dir = std::getenv("JOINTLAB_TEST_PG_DIR");
  if (!dir || !*dir) return "";
  std::ifstream in(std::string(dir) + "/url");
  std::string url;
  std::getline(in, url);
  return url;
}

}  // namespace jltest_support
