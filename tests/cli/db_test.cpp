// `jointlab db`, `jointlab worker` and `serve --db` as a user calls them: a password on the
// command line is refused (exit 2) before anything is opened; bad usage exits 2.
#include <sys/wait.h>

#include <cstdlib>
#include <string>

#include <gtest/gtest.h>

namespace {

int Exit(const std::string& args) {
  const int st =
      std::system((std::string(JOINTLAB_BINARY) + " " + args + " > /dev/null 2>&1").c_str());
  return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

TEST(StoreUrlTest, APasswordOnTheCommandLineIsRefused) {
  EXPECT_EQ(Exit("serve --db postgresql://lab:secret@127.0.0.1:1/jl --listen 127.0.0.1:0"), 2);
  EXPECT_EQ(Exit("worker --db 'postgresql://lab@127.0.0.1:1/jl?password=secret' --workers 1"), 2);
  EXPECT_EQ(Exit("db copy ./x.db postgresql://lab:secret@127.0.0.1:1/jl"), 2);
}

TEST(StoreUrlTest, BadUsageAndUnreachableStoresExitTwo) {
  EXPECT_EQ(Exit("db"), 2);
  EXPECT_EQ(Exit("db copy onlyone"), 2);
  EXPECT_EQ(Exit("db --help"), 0);
  EXPECT_EQ(Exit("worker"), 2);  // --db is required
  EXPECT_EQ(Exit("worker --db postgresql://lab@127.0.0.1:1/jl --workers 0"), 2);
  // No server: at once with --db-wait 0, after the wait otherwise.
  EXPECT_EQ(Exit("worker --db postgresql://lab@127.0.0.1:1/jl --workers 1 --db-wait 0"), 2);
  EXPECT_EQ(Exit("worker --db postgresql://lab@127.0.0.1:1/jl --workers 1 --db-wait 2"), 2);
  EXPECT_EQ(Exit("worker --db postgresql://lab@127.0.0.1:1/jl --db-wait -1"), 2);
  EXPECT_EQ(Exit("db copy /nonexistent/dir/a.db postgresql://lab@127.0.0.1:1/jl"), 2);
}

}  // namespace
