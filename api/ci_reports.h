// What CI dashboards read: a job's thresholds as a JUnit XML report, a status badge as SVG,
// and the server's state in the Prometheus text format. Pure functions of their inputs.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "jointlab/storage/store.h"
#include "process_memory.h"

namespace jointlab::api {

/// The JUnit XML report (GitLab, Jenkins) of a finished job document (GET /api/v1/jobs/{id}):
/// one test suite, one test case per threshold (its metric, limit and value): a <failure>
/// when missed, an <error> in every case when the job failed or was cancelled. A job without
/// thresholds gets one test case for the job itself. `job_url` goes into the properties.
std::string JunitXml(const nlohmann::json& job, const std::string& job_url);

/// A badge: the left text (`label`) on grey, the right text (`value`) on `color` (#rrggbb),
/// 20 px high, widths from the text, with a <title> for screen readers.
std::string BadgeSvg(const std::string& label, const std::string& value, const std::string& color);

/// The badge of a job document: status, or with `metric` its value (coloured by its threshold
/// when it has one, else by the job's verdict).
std::string JobBadgeSvg(const nlohmann::json& job, const std::string& metric);

/// A number for people: 4 significant digits, accuracies and improvements as percentages.
std::string MetricText(const std::string& metric, double v);

/// Escapes text for XML (attributes and content); control characters become spaces.
std::string XmlEscape(const std::string& s);

/// Everything GET /metrics reports.
struct ServerMetrics {
  storage::JobStatistics jobs;                   ///< by status and type, durations by type
  std::vector<double> duration_bounds;           ///< the histogram's bucket bounds, s
  int64_t queue_depth = 0;                       ///< queued jobs
  int workers_busy = 0, workers_idle = 0;        ///< worker processes by state
  int event_streams = 0, event_streams_max = 0;  ///< open server-sent event streams
  std::string version;                           ///< jointlab's
  /// HTTP requests answered: (route pattern, method, status code) -> count.
  std::map<std::tuple<std::string, std::string, int>, uint64_t> requests;
  ProcessMemory memory;  ///< the server process's (not its workers')
};

/// The bucket bounds of the job duration histogram, s.
std::vector<double> JobDurationBounds();

/// ServerMetrics in the Prometheus text exposition format 0.0.4.
std::string PrometheusText(const ServerMetrics& m);

}  // namespace jointlab::api
