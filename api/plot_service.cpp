#include "plot_service.h"

#include <algorithm>
#include <future>

#include "jointlab/render/renderer.h"
#include "plots.h"
#include "spec.h"
#include "spec_runner.h"
#include "study_job.h"

namespace jointlab::api {

Status PlotServiceOptions::Validate() const {
  if (max_pending < 1 || max_pending > 1024)
    return Status::Invalid("max_pending", "must be within 1..1024");
  if (cache_size > 4096) return Status::Invalid("cache_size", "must be within 0..4096");
  return Status::Ok();
}

struct PlotService::Task {
  render::PlotSpec spec;
  std::promise<Result<std::vector<uint8_t>>> done;
};

PlotService::PlotService(const PlotServiceOptions& options) : o_(options) {}

Result<std::unique_ptr<PlotService>> PlotService::Create(const PlotServiceOptions& options) {
  JL_RETURN_IF_ERROR(options.Validate());
  std::unique_ptr<PlotService> s(new PlotService(options));
  PlotService* p = s.get();
  s->thread_ = std::thread([p] { p->Loop(); });
  return s;
}

PlotService::~PlotService() {
  Shutdown();
  if (thread_.joinable()) thread_.join();
}

void PlotService::Shutdown() {
  std::deque<std::shared_ptr<Task>> left;
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
    left.swap(queue_);
  }
  cv_.notify_all();
  for (auto& t : left)
    t->done.set_value(Status(StatusCode::kUnavailable, "the server is stopping"));
}

void PlotService::Loop() {
  std::unique_ptr<render::Renderer> renderer;
  Status failed;
  for (;;) {
    std::shared_ptr<Task> t;
    {
      std::unique_lock<std::mutex> lock(mu_);
      cv_.wait(lock, [this] { return stop_ || !queue_.empty(); });
      if (stop_) return;
      t = queue_.front();
      queue_.pop_front();
    }
    if (!renderer && failed.ok()) {
      auto r = render::Renderer::Create();
      if (r.ok())
        renderer = std::move(*r);
      else
        failed = r.status();
    }
    if (!renderer) {
      t->done.set_value(Status(StatusCode::kUnavailable,
                               "plots cannot be drawn on this server: " + failed.ToString()));
      continue;
    }
    try {
      t->done.set_value(renderer->RenderPng(t->spec));
    } catch (...) {
      t->done.set_value(Status(StatusCode::kInternal, "the plot could not be drawn"));
    }
  }
}

Result<std::vector<uint8_t>> PlotService::DrawNow(const render::PlotSpec& spec) {
  return Draw(spec, false);
}

Result<std::vector<uint8_t>> PlotService::Draw(const render::PlotSpec& spec, bool queue_limit) {
  auto t = std::make_shared<Task>();
  t->spec = spec;
  auto f = t->done.get_future();
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (stop_) return Status(StatusCode::kUnavailable, "the server is stopping");
    if (queue_limit && static_cast<int>(queue_.size()) >= o_.max_pending)
      return Status(StatusCode::kUnavailable, "too many plots are being drawn; retry");
    queue_.push_back(t);
  }
  cv_.notify_one();
  return f.get();
}

void PlotService::Remember(const std::string& key, const std::vector<uint8_t>& png) {
  if (o_.cache_size == 0) return;
  std::lock_guard<std::mutex> lock(mu_);
  cache_.emplace_front(key, std::make_shared<const std::vector<uint8_t>>(png));
  while (cache_.size() > o_.cache_size) cache_.pop_back();
}

Result<std::vector<uint8_t>> PlotService::RenderStudy(const storage::JobRecord& job,
                                                      const std::string& name, int width,
                                                      int height, const std::string& key) {
  // A study's plots come from its study object alone.
  auto study = server::LoadStudy(job.spec_json);
  if (!study.ok()) return study.status();
  auto result = server::ParseJsonText(job.result_json);
  if (!result.ok() || !result->contains("study"))
    return Status(StatusCode::kInternal, "the study's result has no study object");
  for (server::StandardPlot& p :
       server::StudyPlots(study->spec, (*result)["study"], width, height)) {
    if (p.name != name) continue;
    auto png = Draw(p.spec, false);  // admitted by Render
    if (!png.ok()) return png.status();
    Remember(key, *png);
    return png;
  }
  return Status(StatusCode::kNotFound, "job " + job.id + " has no plot '" + name + "'");
}

Result<std::vector<uint8_t>> PlotService::Render(const storage::JobRecord& job,
                                                 const std::string& name, int width, int height,
                                                 storage::Store& store) {
  const std::string key =
      job.id + "/" + name + "@" + std::to_string(width) + "x" + std::to_string(height);
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (auto it = cache_.begin(); it != cache_.end(); ++it)
      if (it->first == key) {
        cache_.splice(cache_.begin(), cache_, it);
        return *it->second;
      }
  }
  if (job.status != storage::kStatusSucceeded)
    return Status(StatusCode::kFailedPrecondition,
                  "job " + job.id + " is " + job.status + ": only a succeeded job has plots");
  // Admitted before anything is loaded: a refused request has read nothing, and at most
  // max_pending trajectories are in memory for re-renderings at once.
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (stop_) return Status(StatusCode::kUnavailable, "the server is stopping");
    if (admitted_ >= o_.max_pending)
      return Status(StatusCode::kUnavailable, "too many plots are being drawn; retry");
    ++admitted_;
  }
  struct Admission {
    PlotService* s;
    ~Admission() {
      std::lock_guard<std::mutex> lock(s->mu_);
      --s->admitted_;
    }
  } admission{this};
  if (job.type == server::kStudyType) return RenderStudy(job, name, width, height, key);
  // The job's output as the worker had it: trajectories from the store, training reports from
  // the result document.
  auto doc = server::ParseJsonText(job.spec_json);
  if (!doc.ok()) return Status(StatusCode::kInternal, "the stored spec is not JSON");
  auto spec = server::ParseJobSpec(*doc);
  if (!spec.ok())
    return Status(StatusCode::kInternal, "the stored spec: " + spec.status().ToString());
  const std::vector<std::string> names = server::StandardPlotNames(spec->type);
  if (std::find(names.begin(), names.end(), name) == names.end())
    return Status(StatusCode::kNotFound, "job " + job.id + " has no plot '" + name + "'");
  if (!spec->plots)
    return Status(StatusCode::kNotFound,
                  "job " + job.id + " was run with \"plots\": false: it has no plots");
  server::JobOutput out;
  auto result = server::ParseJsonText(job.result_json);
  if (result.ok() && result->contains("reports") && (*result)["reports"].is_object())
    out.reports = (*result)["reports"];
  auto list = store.ListTrajectories(job.id);
  if (!list.ok()) return list.status();
  for (const storage::Trajectory& info : *list) {
    auto t = store.GetTrajectory(job.id, info.name);
    if (!t.ok()) return t.status();
    engine::Trajectory e;
    e.name = t->name;
    e.dt = t->dt;
    const auto rows = static_cast<size_t>(t->rows);
    for (size_t c = 0; c < t->columns.size(); ++c)
      e.Add(t->columns[c],
            std::vector<double>(t->data.begin() + static_cast<long>(c * rows),
                                t->data.begin() + static_cast<long>((c + 1) * rows)));
    out.trajectories.push_back(std::move(e));
  }
  for (server::StandardPlot& p : server::StandardPlots(*spec, out, width, height)) {
    if (p.name != name) continue;
    auto png = Draw(p.spec, false);  // admitted above
    if (!png.ok()) return png.status();
    Remember(key, *png);
    return png;
  }
  return Status(StatusCode::kNotFound, "job " + job.id + " has no plot '" + name + "'");
}

}  // namespace jointlab::api
