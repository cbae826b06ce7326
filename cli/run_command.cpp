#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>
#include <thread>

#include "commands.h"
#include "jointlab/render/renderer.h"
#include "plots.h"
#include "spec.h"
#include "spec_runner.h"
#include "study_job.h"

namespace jointlab::cli {

using namespace server;  // NOLINT: the command drives the server room's runner

namespace {

using nlohmann::json;

constexpr const char* kRunHelp =
    "usage: jointlab run SPEC.json [--out DIR] [--json]\n"
    "       jointlab run --preset paper [--out DIR] [--json]\n"
    "Runs one job spec in this process. SPEC.json may be - for standard input.\n"
    "  --out DIR   write the result document, trajectories (CSV) and models (JSON) to DIR\n"
    "  --json      print the result document on standard output\n"
    "Exit status: 0 success, 1 a threshold missed, 2 bad usage or spec, 3 job failed.\n";

bool ReadAll(const std::string& path, std::string& text) {
  if (path == "-") {
    std::ostringstream ss;
    ss << std::cin.rdbuf();
    text = ss.str();
    return true;
  }
  std::ifstream f(path, std::ios::binary);
  if (!f) return false;
  std::ostringstream ss;
  ss << f.rdbuf();
  text = ss.str();
  return true;
}

Status WriteCsv(const std::filesystem::path& file, const engine::Trajectory& t) {
  FILE* f = std::fopen(file.c_str(), "w");
  if (!f) return Status(StatusCode::kUnavailable, "cannot write " + file.string());
  for (size_t c = 0; c < t.columns.size(); ++c)
    std::fprintf(f, "%s%s", c ? "," : "", t.columns[c].c_str());
  std::fputc('\n', f);
  for (size_t k = 0; k < t.samples(); ++k) {
    for (size_t c = 0; c < t.columns.size(); ++c)
      std::fprintf(f, "%s%.17g", c ? "," : "", t.data[c][k]);
    std::fputc('\n', f);
  }
  const bool ok = std::fclose(f) == 0;
  if (!ok) return Status(StatusCode::kUnavailable, "cannot write " + file.string());
  return Status::Ok();
}

Status WriteText(const std::filesystem::path& file, const std::string& text) {
  std::ofstream f(file, std::ios::binary);
  f << text;
  if (!f) return Status(StatusCode::kUnavailable, "cannot write " + file.string());
  return Status::Ok();
}

Status WriteOut(const std::filesystem::path& dir, const json& doc, const JobSpec& spec,
                const JobOutput& out) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec)
    return Status(StatusCode::kUnavailable, "cannot create " + dir.string() + ": " + ec.message());
  JL_RETURN_IF_ERROR(WriteText(dir / "result.json", doc.dump(2) + "\n"));
  for (const engine::Trajectory& t : out.trajectories)
    JL_RETURN_IF_ERROR(WriteCsv(dir / (t.name + ".csv"), t));
  for (size_t i = 0; i < out.models.size(); ++i) {
    const ModelOutput& m = out.models[i];
    JL_RETURN_IF_ERROR(WriteText(dir / (m.kind + "_model.json"), ModelToJson(m).dump() + "\n"));
  }
  const std::vector<StandardPlot> plots =
      spec.plots ? StandardPlots(spec, out) : std::vector<StandardPlot>{};
  if (!plots.empty()) {
    auto renderer = render::Renderer::Create();
    if (!renderer.ok())
      return Status(StatusCode::kInternal, "plots: " + renderer.status().ToString());
    for (const StandardPlot& p : plots) {
      auto png = (*renderer)->RenderPng(p.spec);
      if (!png.ok())
        return Status(StatusCode::kInternal, "plot " + p.name + ": " + png.status().ToString());
      std::ofstream f(dir / (p.name + ".png"), std::ios::binary);
      f.write(reinterpret_cast<const char*>(png->data()),
              static_cast<std::streamsize>(png->size()));
      if (!f)
        return Status(StatusCode::kUnavailable,
                      "cannot write " + (dir / (p.name + ".png")).string());
    }
  }
  return Status::Ok();
}

double Metric(const json& doc, const char* name) {
  return doc["metrics"].value(name, std::nan(""));
}

}  // namespace

void PrintPaperTable(const json& doc) {
  const json& ph = doc["spec"]["phases"];
  const double end = doc["spec"]["reference"].value("duration", 0.0);
  const double m_to = ph["measure_to"], a_from = ph["apply_from"], w_to = ph["window_to"],
               s_from = ph["settled_from"];
  const double s_to = ph["settled_to"].get<double>() > 0 ? ph["settled_to"].get<double>() : end;
  char win[8][96];
  std::snprintf(win[0], sizeof win[0], "fitted window %g..%g s", ph["measure_from"].get<double>(),
                m_to);
  std::snprintf(win[1], sizeof win[1], "model run on, %g..%g s, u = r", m_to, end);
  std::snprintf(win[2], sizeof win[2], "u = r, whole run 0..%g s", end);
  std::snprintf(win[3], sizeof win[3], "u = r, settled %g..%g s", s_from, s_to);
  std::snprintf(win[4], sizeof win[4], "controller on, settled %g..%g s", s_from, s_to);
  std::snprintf(win[5], sizeof win[5], "controller on, paper window %g..%g s", a_from, w_to);
  std::printf("\n  %-38s %11s %11s   %s\n", "figure", "paper", "jointlab", "measured on");
  auto row = [](const char* what, const char* paper, double v, const char* unit, const char* w) {
    char buf[32];
    if (std::string(unit) == "%")
      std::snprintf(buf, sizeof buf, "%.1f %%", 100 * v);
    else
      std::snprintf(buf, sizeof buf, "%.4f %s", v, unit);
    std::printf("  %-38s %11s %11s   %s\n", what, paper, buf, w);
  };
  row("RKNN max error", "0.016 deg", Metric(doc, "rknn_max_error_deg"), "deg", win[0]);
  row("RKNN accuracy", "96 %", Metric(doc, "rknn_accuracy"), "%", win[0]);
  row("RKNN drift past its window", "-", Metric(doc, "rknn_extrapolation_max_error_deg"), "deg",
      win[1]);
  row("max error without the algorithm", "0.121 deg", Metric(doc, "baseline_max_error_whole_deg"),
      "deg", win[2]);
  row("  the same, settled", "-", Metric(doc, "baseline_settled_max_error_deg"), "deg", win[3]);
  row("tracking max error with controller", "0.012 deg",
      Metric(doc, "tracking_settled_max_error_deg"), "deg", win[4]);
  row("tracking RMSE with controller", "0.0026 deg", Metric(doc, "tracking_settled_rmse_deg"),
      "deg", win[4]);
  row("  model-predicted max error", "-", Metric(doc, "model_predicted_settled_max_error_deg"),
      "deg", win[4]);
  row("  model-predicted RMSE", "-", Metric(doc, "model_predicted_settled_rmse_deg"), "deg",
      win[4]);
  row("improvement (settled max)", "90 %", Metric(doc, "improvement"), "%",
      "vs u = r on the same window");
  row("improvement vs whole-run baseline", "90 %", Metric(doc, "improvement_vs_whole"), "%",
      "as the paper divides");
  row("tracking max error, paper window", "0.012 deg", Metric(doc, "tracking_max_error_deg"), "deg",
      win[5]);
  row("tracking RMSE, paper window", "0.0026 deg", Metric(doc, "tracking_rmse_deg"), "deg", win[5]);
  std::printf(
      "\n  Switch-on transient: at %g s the joint already lags its reference by %.4f deg (u = r "
      "until\n"
      "  then); a feed-forward cannot undo an existing error and the closed loop works it off "
      "slowly,\n"
      "  so the paper window %g..%g s keeps that maximum whatever the controller does. The "
      "paper's\n"
      "  figures are compared on the settled window %g..%g s.\n",
      a_from, Metric(doc, "switch_on_error_deg"), a_from, w_to, s_from, s_to);
  const json& t = doc["timing"];
  std::printf(
      "\n  identify %.2f s + controller %.2f s = %.2f s of training (the paper's budget: %.2f s "
      "between\n"
      "  measuring and applying); whole job %.2f s\n",
      t.value("identify_s", 0.0), t.value("controller_s", 0.0), t.value("train_s", 0.0),
      t.value("phase_budget_s", 0.0), t.value("total_s", 0.0));
}

namespace {

void PrintSummary(const json& doc) {
  std::printf("%s job%s%s: %s\n", doc["type"].get<std::string>().c_str(),
              doc["spec"]["name"].get<std::string>().empty() ? "" : " ",
              doc["spec"]["name"].get<std::string>().c_str(),
              doc["status"].get<std::string>().c_str());
  if (doc["type"] != "experiment")
    for (auto it = doc["metrics"].begin(); it != doc["metrics"].end(); ++it)
      std::printf("  %-36s %12.6f\n", it.key().c_str(), it.value().get<double>());
  for (auto it = doc["thresholds"].begin(); it != doc["thresholds"].end(); ++it) {
    const json& t = it.value();
    std::printf("  threshold %-26s %s %g: %s\n", it.key().c_str(),
                t["kind"] == "max" ? "<=" : ">=", t["limit"].get<double>(),
                t["passed"].get<bool>() ? "passed" : "MISSED");
  }
  if (doc["type"] == "experiment") {
    PrintPaperTable(doc);
  } else {
    std::printf("  total time %.3f s\n", doc["timing"].value("total_s", 0.0));
  }
}

// What the command line asked for.
struct RunArgs {
  std::string spec_path, out_dir, preset;
  bool as_json = false;
};

// Reads the command line into `o`; kExitOk after --help, kExitUsage after a bad option (both
// printed), -1 to go on.
int ParseRunArgs(const std::vector<std::string>& args, RunArgs& o) {
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    if (a == "--help" || a == "-h") {
      std::fputs(kRunHelp, stdout);
      return kExitOk;
    } else if (a == "--json") {
      o.as_json = true;
    } else if (a == "--out" || a == "--preset") {
      if (i + 1 >= args.size()) {
        std::fprintf(stderr, "jointlab run: %s needs a value\n%s", a.c_str(), kRunHelp);
        return kExitUsage;
      }
      (a == "--out" ? o.out_dir : o.preset) = args[++i];
    } else if (a.size() > 1 && a[0] == '-' && a != "-") {
      std::fprintf(stderr, "jointlab run: unknown option %s\n%s", a.c_str(), kRunHelp);
      return kExitUsage;
    } else if (o.spec_path.empty()) {
      o.spec_path = a;
    } else {
      std::fprintf(stderr, "jointlab run: one spec only (got %s and %s)\n", o.spec_path.c_str(),
                   a.c_str());
      return kExitUsage;
    }
  }
  if (o.spec_path.empty() == o.preset.empty()) {
    std::fprintf(stderr, "jointlab run: give a spec file or --preset paper\n%s", kRunHelp);
    return kExitUsage;
  }
  return -1;
}

// The spec document: the preset's, or the file's (- for standard input); false after saying why.
bool LoadSpecDocument(const RunArgs& o, json& doc) {
  if (!o.preset.empty()) {
    if (o.preset != "paper") {
      std::fprintf(stderr, "jointlab run: unknown preset '%s' (known: paper)\n", o.preset.c_str());
      return false;
    }
    doc = json{{"type", "experiment"}, {"name", "paper"}};
    return true;
  }
  std::string text;
  if (!ReadAll(o.spec_path, text)) {
    std::fprintf(stderr, "jointlab run: cannot read %s\n", o.spec_path.c_str());
    return false;
  }
  auto parsed = ParseJsonText(text);
  if (!parsed.ok()) {
    std::fprintf(stderr, "jointlab run: %s: %s\n", o.spec_path.c_str(),
                 parsed.status().ToString().c_str());
    return false;
  }
  doc = std::move(*parsed);
  return true;
}

// Without a server, a model id is the path of a model file written by `--out`.
RunContext LocalContext() {
  RunContext ctx;
  const unsigned cores = std::thread::hardware_concurrency();  // a local run has the machine
  ctx.threads = cores > 0 ? static_cast<int>(std::min(cores, 64u)) : 1;
  ctx.load_model = [](const std::string& id) -> Result<ModelOutput> {
    std::string text;
    if (!ReadAll(id, text)) return Status(StatusCode::kNotFound, "no model file '" + id + "'");
    auto j = ParseJsonText(text);
    if (!j.ok()) return Status::Invalid("", "model file '" + id + "': " + j.status().message());
    return ModelFromJson(*j);
  };
  return ctx;
}

// A study in this process: its children in sequence, a line for each as it ends; the study's
// result document (with its table and, with --out, its plots, CSV and best spec).
int RunStudy(const RunArgs& o, const json& doc) {
  auto study = PrepareStudy(doc);
  if (!study.ok()) {
    std::fprintf(stderr, "jointlab run: %s\n", study.status().ToString().c_str());
    return kExitUsage;
  }
  const RunContext ctx = LocalContext();
  const auto run_child = [&ctx](const json& child) {
    study::ChildState r;
    auto spec = ParseJobSpec(child);
    if (!spec.ok()) {
      r.status = "failed";
      r.error = spec.status().ToString();
      return r;
    }
    auto out = RunJob(*spec, ctx);
    r.status = out.ok() ? "succeeded" : "failed";
    if (!out.ok()) r.error = out.status().ToString();
    if (out.ok())
      for (const auto& [k, v] : out->metrics) r.metrics[k] = v;
    return r;
  };
  const std::string objective = study->spec.objective;
  const auto on_child = [&objective](const study::ChildState& c, int done, int64_t total) {
    const auto it = c.metrics.find(objective);
    std::fprintf(
        stderr, "jointlab run: child %d/%lld seed %llu: %s%s%s\n", done,
        static_cast<long long>(total), static_cast<unsigned long long>(c.seed), c.status.c_str(),
        it != c.metrics.end() ? (", " + objective + " " + std::to_string(it->second)).c_str() : "",
        c.error.empty() ? "" : (": " + c.error).c_str());
  };
  const std::vector<study::ConfigState> configs = RunStudyInProcess(*study, run_child, on_child);
  std::unique_ptr<render::Renderer> renderer;
  if (!o.out_dir.empty()) {
    auto r = render::Renderer::Create();
    if (r.ok()) renderer = std::move(*r);
  }
  const PlotDrawer draw = [&renderer](const render::PlotSpec& p) -> Result<std::vector<uint8_t>> {
    if (!renderer) return Status(StatusCode::kUnavailable, "no renderer");
    return renderer->RenderPng(p);
  };
  const storage::JobOutcome outcome = StudyOutcome("local", *study, configs, false, draw);
  json result = json::parse(outcome.result_json);
  if (!o.out_dir.empty()) {
    std::error_code ec;
    std::filesystem::create_directories(o.out_dir, ec);
    Status st = WriteText(std::filesystem::path(o.out_dir) / "result.json", result.dump(2) + "\n");
    for (const storage::Artifact& a : outcome.artifacts)
      if (st.ok())
        st = WriteText(std::filesystem::path(o.out_dir) / a.name,
                       std::string(a.bytes.begin(), a.bytes.end()));
    if (st.ok() && result["study"]["best"].is_object())
      st = WriteText(std::filesystem::path(o.out_dir) / "best.json",
                     result["study"]["best"]["spec"].dump(2) + "\n");
    if (!st.ok()) {
      std::fprintf(stderr, "jointlab run: %s\n", st.ToString().c_str());
      return kExitUsage;
    }
  }
  if (o.as_json) {
    std::fputs((result.dump(2, ' ', false, json::error_handler_t::replace) + "\n").c_str(), stdout);
  } else {
    std::printf("study %s: %s\n", study->spec.name.c_str(), outcome.status.c_str());
    if (!outcome.error.empty()) std::printf("  error: %s\n", outcome.error.c_str());
    PrintStudy(result);
    for (auto it = result["thresholds"].begin(); it != result["thresholds"].end(); ++it)
      std::printf("  constraint %s %s %g: %s\n", it.key().c_str(),
                  it.value()["kind"] == "max" ? "<=" : ">=", it.value()["limit"].get<double>(),
                  it.value()["passed"].get<bool>() ? "passed" : "MISSED");
  }
  return JobExitStatus(result);
}

}  // namespace

int RunCommand(const std::vector<std::string>& args) {
  RunArgs o;
  if (const int rc = ParseRunArgs(args, o); rc >= 0) return rc;
  json doc;
  if (!LoadSpecDocument(o, doc)) return kExitUsage;
  if (IsStudyDocument(doc)) return RunStudy(o, doc);
  auto spec = ParseJobSpec(doc);
  if (!spec.ok()) {
    std::fprintf(stderr, "jointlab run: %s\n", spec.status().ToString().c_str());
    return kExitUsage;
  }
  const RunContext ctx = LocalContext();
  auto out = RunJob(*spec, ctx);
  if (!out.ok()) {
    const bool bad_input = out.status().code() == StatusCode::kInvalidArgument;
    std::fprintf(stderr, "jointlab run: %s%s\n",
                 bad_input ? "" : "job failed: ", out.status().ToString().c_str());
    return bad_input ? kExitUsage : kExitJobFailed;
  }
  const json result = ResultDocument("local", *spec, *out, "succeeded");
  if (!o.out_dir.empty()) {
    const Status st = WriteOut(o.out_dir, result, *spec, *out);
    if (!st.ok()) {
      std::fprintf(stderr, "jointlab run: %s\n", st.ToString().c_str());
      return kExitUsage;
    }
  }
  if (o.as_json) {
    std::fputs((result.dump(2, ' ', false, json::error_handler_t::replace) + "\n").c_str(), stdout);
  } else {
    PrintSummary(result);
  }
  for (const ThresholdResult& t : EvaluateThresholds(*spec, *out))
    if (!t.passed) return kExitThresholdMissed;
  return kExitOk;
}

}  // namespace jointlab::cli
