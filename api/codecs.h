// JSON and CSV codecs of the API: job documents, trajectories, models and datasets' metadata
// (the uploads' readers are in dataset_codecs.h).
#pragma once

#include <map>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "errors.h"
#include "jointlab/storage/records.h"

namespace jointlab::api {

/// Dumps JSON for a response: compact, invalid UTF-8 replaced, never throws on content.
std::string DumpJson(const nlohmann::json& j);

/// The job document of GET /api/v1/jobs/{id}: the job's own fields (id, name, type, status,
/// attempt, max_attempts, cancel_requested, progress, created_at, started_at, finished_at,
/// error, note, links) and, once it has one, every field of its result document. The stored
/// result document of a succeeded job is spliced in as text, not parsed again.
std::string JobDocument(const storage::JobRecord& job);

/// The short form listed by GET /api/v1/jobs (no spec, no result). With the job's `metrics`
/// (of a succeeded job) it also carries `key_metrics` (those of KeyMetricNames it has) and
/// `thresholds_passed` (whether every threshold of its spec holds; null without thresholds).
/// With `extra` names as well, a `metrics` object of those it has (the list's ?metrics=).
nlohmann::json JobSummary(const storage::JobRecord& job,
                          const std::map<std::string, double>* metrics = nullptr,
                          const std::vector<std::string>* extra = nullptr);

/// An identify job's model judged from its metrics as its warnings judge it (validation RMSE,
/// else the fitted one): "worse_than_nothing" (above y = u), "worse_than_linear", "not_finite",
/// "ok"; "" for a job without those figures.
std::string ModelVerdict(const std::map<std::string, double>& metrics);

/// The figures the jobs table shows: rknn_accuracy, tracking_settled_max_error_deg,
/// tracking_settled_rmse_deg, improvement (and tracking_max_error_deg, tracking_rmse_deg of a
/// simulate job).
const std::vector<std::string>& KeyMetricNames();

/// A model as GET /api/v1/models/{id} gives it (the ModelToJson form plus job_id and
/// created_at). Structure and scaling are parsed from their stored JSON text.
nlohmann::json ModelDocument(const storage::Model& m);

/// Appends the shortest text that reads back as `v` ("NaN", "inf", "-inf" for the others
/// when `json` is false; null for them when it is true).
void AppendNumber(std::string& out, double v, bool json);

/// A 2-D array (trajectory or dataset) as CSV with a header row, column-major `data`.
std::string ArrayCsv(const std::vector<std::string>& columns, int64_t rows,
                     const std::vector<double>& data);

/// The same as a JSON object text: {...meta, "columns": [...], "rows": n, "data": [[col0],
/// [col1], ...]}; `meta` (an object) gives the leading fields.
std::string ArrayJson(const nlohmann::json& meta, const std::vector<std::string>& columns,
                      int64_t rows, const std::vector<double>& data);

/// Dataset metadata (no data): id, name, dt, columns, rows, created_at, links.
nlohmann::json DatasetInfo(const storage::Dataset& d);
/// Every signal (column) of a dataset with its unit (s for t, the dataset's for u and y, null
/// for the other columns a CSV kept: their unit is not known) and min, max, mean and RMS over
/// its samples.
nlohmann::json DatasetSignals(const storage::Dataset& d);

}  // namespace jointlab::api
