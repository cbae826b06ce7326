// A MAT upload's import in a child process (`jointlab mat-import`, spawned with posix_spawn from
// the server's own binary): libmatio's CPU, memory and temporary file are the child's, bounded by
// its limits and by a wall-clock deadline here; the server only ever holds the body and the
// three signals.
#pragma once

#include <cstddef>
#include <string>
#include <string_view>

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

}  // namespace jointlab::api
