// Exit statuses of every `jointlab` command (interface.md), shared by the command-line room and
// the worker process (`jointlab worker`, started by serve).
#pragma once

namespace jointlab::server {

/// Exit codes.
inline constexpr int kExitOk = 0;
inline constexpr int kExitThresholdMissed = 1;
inline constexpr int kExitUsage = 2;
inline constexpr int kExitJobFailed = 3;

}  // namespace jointlab::server
