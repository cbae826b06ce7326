// A MAT upload's import in a child process (`jointlab mat-import`, spawned with posix_spawn from
// the server's own binary): libmatio's CPU, memory and temporary file are the child's, bounded by
// its limits and by a wall-clock deadline here; the server only ever holds the body and the
// three signals.
#pragma once

#include <cstddef>
#include <string>
#include <string_view>

#include <sys/types.h>

#include "jointlab/matfile/mat_import.h"
#include "jointlab/status.h"

namespace jointlab::api {

/// How a child import runs.
struct MatProcessOptions {
  std::string exe;         ///< the jointlab binary (the server's own)
  double seconds = 15;     ///< wall-clock deadline: past it the child is killed (SIGKILL)
  size_t memory_mb = 0;    ///< address space the import may add (its RLIMIT_AS); > 0
  double cpu_seconds = 0;  ///< RLIMIT_CPU; 0: two thirds of `seconds`, at least 1
};

/// Runs matfile::ReadMatSignals(bytes, sel) in a child. Its own errors come back as they are;
/// a child that runs out of time or memory, or dies by a signal, gives kInvalidArgument on ""
/// saying that the file could not be read within the limits and which; kUnavailable when no
/// child can be started; kInternal when it answers nonsense. The child is always reaped.
Result<matfile::MatSignals> ImportMatInChild(const MatProcessOptions& o, std::string_view bytes,
                                             const matfile::MatSelection& sel);

/// Runs matfile::ListMatVariables(bytes, max_bytes) in a child, with the errors of
/// ImportMatInChild.
Result<matfile::MatListing> ListMatInChild(const MatProcessOptions& o, std::string_view bytes,
                                           size_t max_bytes);

/// A MAT import's (or listing's) request written to an unlinked temporary file (in $TMPDIR, else
/// /tmp) as the upload arrives: the head for `sel`, then the file's bytes; Finish() sets the head's
/// size. Disk, not the server's memory, holds the file until the child reads it.
class MatRequestFile {
 public:
  /// Opens the file and writes the head; ok() says whether it could. `list`: a listing's request
  /// (of sel.max_bytes alone).
  explicit MatRequestFile(const matfile::MatSelection& sel, bool list = false);
  ~MatRequestFile();
  MatRequestFile(const MatRequestFile&) = delete;
  MatRequestFile& operator=(const MatRequestFile&) = delete;
  bool ok() const { return fd_ >= 0 && error_.empty(); }
  /// The next bytes of the MAT file; false (and error() set) when they cannot be written.
  bool Append(const char* data, size_t n);
  /// After the last Append: the head rewritten with the file's size.
  bool Finish();
  int fd() const { return fd_; }
  size_t file_bytes() const { return bytes_; }
  /// Why the file could not be made or written (errno's text), empty when fine.
  const std::string& error() const { return error_; }

 private:
  bool WriteAll(const char* data, size_t n, off_t at);
  std::string Head(size_t n) const;
  matfile::MatSelection sel_;
  bool list_ = false;
  int fd_ = -1;
  size_t bytes_ = 0;
  off_t end_ = 0;
  std::string error_;
};

/// The same, for a request already written to a file: `request_fd` holds
/// matfile::EncodeMatRequestHead(file size, sel) and then the file, from offset 0; it becomes the
/// child's standard input (the server holds none of the file). The descriptor stays the
/// caller's.
Result<matfile::MatSignals> ImportMatRequestFileInChild(const MatProcessOptions& o, int request_fd,
                                                        const matfile::MatSelection& sel);

/// The listing's twin of ImportMatRequestFileInChild (a MatRequestFile made with list = true).
Result<matfile::MatListing> ListMatRequestFileInChild(const MatProcessOptions& o, int request_fd,
                                                      size_t max_bytes);

}  // namespace jointlab::api
