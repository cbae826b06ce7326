// Handlers of /api/v1/datasets: upload (CSV or JSON), list, get.
#include <cmath>
#include <cstdlib>

#include "codecs.h"
#include "spec.h"

// Last: it includes httplib.h, whose <resolv.h> `_res` macro breaks Eigen headers after it.
#include "api_impl.h"

namespace jointlab::api {

void Api::Impl::CreateDataset(const Call& c, Response& res) {
  std::string name;
  double dt = 0;
  if (auto it = c.query.find("name"); it != c.query.end()) {
    if (it->second.size() > 200) {
      SendError(res, Err(400, codes::kInvalidQuery, "is longer than 200 characters", "name"));
      return;
    }
    name = it->second;
  }
  std::string unit;
  if (auto it = c.query.find("unit"); it != c.query.end()) {
    server::Unit u;
    if (!server::ParseUnit(it->second, u)) {
      SendError(res, Err(400, codes::kInvalidQuery,
                         "must be one of rad, deg, m, mm (the unit of u and y)", "unit"));
      return;
    }
    unit = it->second;
  }
  if (auto it = c.query.find("dt"); it != c.query.end()) {
    char* end = nullptr;
    dt = std::strtod(it->second.c_str(), &end);
    if (it->second.empty() || *end != '\0' || !std::isfinite(dt) || dt <= 0) {
      SendError(res, Err(400, codes::kInvalidQuery, "must be a number > 0 (seconds)", "dt"));
      return;
    }
  }
  const std::string mt = MediaType(c.req);
  const std::string& body = c.req.body;
  const size_t first = body.find_first_not_of(" \t\r\n");
  const bool is_json = mt == "application/json" ||
                       (mt.size() > 5 && mt.compare(mt.size() - 5, 5, "+json") == 0) ||
                       (mt != "text/csv" && first != std::string::npos && body[first] == '{');
  DatasetParse p;
  if (is_json) {
    auto doc = server::ParseJsonText(body, 16);
    if (!doc.ok()) {
      SendError(res, Err(400, codes::kInvalidJson, doc.status().message()));
      return;
    }
    p = ParseDatasetJson(*doc, name);
    if (p.ok && dt > 0) p.dataset.dt = dt;
  } else {
    p = ParseDatasetCsv(body, name, dt);
  }
  if (!p.ok) {
    SendError(res, p.error);
    return;
  }
  if (!unit.empty()) p.dataset.unit = unit;
  auto store = Store(res);
  if (!store) return;
  auto d = (*store)->CreateDataset(std::move(p.dataset));
  if (!d.ok()) {
    SendError(res, FromStatus(d.status(), codes::kInvalidDataset));
    return;
  }
  res.set_header("Location", "/api/v1/datasets/" + d->id);
  SendJson(res, 201, DumpJson(DatasetInfo(*d)));
}

void Api::Impl::ListDatasets(const Call&, Response& res) {
  auto store = Store(res);
  if (!store) return;
  auto all = (*store)->ListDatasets();
  if (!all.ok()) {
    SendError(res, FromStatus(all.status()));
    return;
  }
  json arr = json::array();
  for (const storage::Dataset& d : *all) arr.push_back(DatasetInfo(d));
  SendJson(res, 200, DumpJson({{"datasets", std::move(arr)}}));
}

void Api::Impl::GetDataset(const Call& c, Response& res) {
  const bool with_data = c.query.count("format") > 0;
  bool csv = false;
  if (!Format(c, res, csv)) return;
  auto store = Store(res);
  if (!store) return;
  auto d = (*store)->GetDataset(c.params[0]);
  if (!d.ok()) {
    SendError(res, FromStatus(d.status()));
    return;
  }
  if (!with_data) {
    SendJson(res, 200, DumpJson(DatasetInfo(*d)));
  } else if (csv) {
    res.status = 200;
    res.set_content(ArrayCsv(d->columns, d->rows, d->data), "text/csv; charset=utf-8");
  } else {
    json meta = DatasetInfo(*d);
    meta.erase("columns");
    meta.erase("rows");
    SendJson(res, 200, ArrayJson(meta, d->columns, d->rows, d->data));
  }
}

void Api::Impl::DeleteDataset(const Call& c, Response& res) {
  bool cascade = false, dry_run = false;
  if (!CascadeParam(c, res, cascade, dry_run)) return;
  auto store = Store(res);
  if (!store) return;
  SendDeletion((*store)->DeleteDataset(c.params[0], cascade, dry_run), dry_run, **store, res);
}

}  // namespace jointlab::api
