// `jointlab export`: a trained model as files for a drive's or a robot controller's loop, from a
// model file (`run --out`, `GET /api/v1/models/{id}`) or a model id on a server.
#include <sys/stat.h>

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "commands.h"
#include "http_client.h"
#include "model_export.h"

namespace jointlab::cli {

namespace {

using nlohmann::json;

constexpr const char* kExportHelp =
    "usage: jointlab export MODEL_FILE|MODEL_ID --out DIR [--format onnx|c]\n"
    "                       [--precision double|float] [--period S] [--prefix P] [--server URL]\n"
    "                       [--token T]\n"
    "Writes a controller as controller.onnx or controller.h + controller.c, an RKNN as\n"
    "model.onnx + model_init.onnx or model.h + model.c, a linear_rknn model (the\n"
    "identification of measured records) the same way, as a twin with its linear part.\n"
    "  MODEL_FILE   a model document: *_model.json of `jointlab run --out`, or what\n"
    "               GET /api/v1/models/ID returned\n"
    "  MODEL_ID     a model on the server of --server (token: --token or JOINTLAB_TOKEN)\n"
    "  --format     onnx (default; opset 17) or c (C99, no heap, no libm but tanh)\n"
    "  --precision  double (default) or float\n"
    "  --period S   a controller's loop period, s; default: the period it was applied at\n"
    "  --prefix P   C: files P.h and P.c, symbols P_step..., macros P_WINDOW... (several\n"
    "               controllers in one program: one prefix each)\n"
    "Exit status: 0 written, 2 usage, a bad or unexportable model, or a transport error.\n";

int Usage(const std::string& msg) {
  std::fprintf(stderr, "jointlab export: %s\n%s", msg.c_str(), kExportHelp);
  return kExitUsage;
}

int Fail(const std::string& msg) {
  std::fprintf(stderr, "jointlab export: %s\n", msg.c_str());
  return kExitUsage;
}

struct ExportArgs {
  std::string model, out, url, token;
  server::ModelExportRequest request;
};

int ParseExportArgs(const std::vector<std::string>& args, ExportArgs& o) {
  if (const char* env = std::getenv("JOINTLAB_TOKEN")) o.token = env;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    if (a == "--help" || a == "-h") {
      std::fputs(kExportHelp, stdout);
      return kExitOk;
    }
    if (a == "--out" || a == "--format" || a == "--precision" || a == "--period" ||
        a == "--prefix" || a == "--server" || a == "--token") {
      if (i + 1 >= args.size()) return Usage(a + " needs a value");
      const std::string& v = args[++i];
      if (a == "--out") o.out = v;
      if (a == "--server") o.url = v;
      if (a == "--token") o.token = v;
      if (a == "--prefix") o.request.c_prefix = v;
      if (a == "--format" && !deploy::ParseFormat(v, o.request.format))
        return Usage("--format: must be onnx or c, not " + v);
      if (a == "--precision" && !deploy::ParsePrecision(v, o.request.precision))
        return Usage("--precision: must be double or float, not " + v);
      if (a == "--period") {
        char* end = nullptr;
        o.request.control_period_s = std::strtod(v.c_str(), &end);
        if (v.empty() || *end || !(o.request.control_period_s > 0) ||
            !std::isfinite(o.request.control_period_s))
          return Usage("--period: not a number of seconds > 0: " + v);
      }
    } else if (!a.empty() && a[0] == '-') {
      return Usage("unknown option " + a);
    } else if (o.model.empty()) {
      o.model = a;
    } else {
      return Usage("one model only");
    }
  }
  if (o.model.empty()) return Usage("give a model file or a model id");
  if (o.out.empty()) return Usage("give --out DIR");
  while (!o.url.empty() && o.url.back() == '/') o.url.pop_back();
  return -1;
}

// The model document: from the file, or from the server when no such file exists.
int LoadModel(const ExportArgs& o, json& doc) {
  std::error_code ec;
  if (std::filesystem::is_regular_file(o.model, ec)) {
    std::ifstream in(o.model, std::ios::binary);
    std::stringstream s;
    s << in.rdbuf();
    doc = json::parse(s.str(), nullptr, false);
    if (doc.is_discarded() || !doc.is_object())
      return Fail(o.model + ": not a JSON model document");
    return -1;
  }
  const bool id =
      !o.model.empty() && o.model.size() <= 64 &&
      o.model.find_first_not_of("0123456789abcdefghijklmnopqrstuvwxyz") == std::string::npos;
  if (!id) return Fail(o.model + ": no such file, and not a model id");
  if (o.url.empty()) return Fail(o.model + ": no such file; for a model id give --server URL");
  api::HttpClient client(o.url, o.token, 60);
  if (!client.Valid()) return Usage("--server: not an http:// URL: " + o.url);
  const api::HttpReply r = client.Get("/api/v1/models/" + o.model);
  if (!r.reached || r.status != 200) return Fail("model " + o.model + ": " + r.ErrorText());
  doc = json::parse(r.body, nullptr, false);
  if (doc.is_discarded() || !doc.is_object()) return Fail("the server's answer is not JSON");
  return -1;
}

}  // namespace

int ExportCommand(const std::vector<std::string>& args) {
  ExportArgs o;
  if (int rc = ParseExportArgs(args, o); rc >= 0) return rc;
  json doc;
  if (int rc = LoadModel(o, doc); rc >= 0) return rc;
  auto m = server::ModelFromJson(doc);
  if (!m.ok()) return Fail(o.model + ": " + m.status().ToString());
  if (doc.contains("job_id") && doc["job_id"].is_string())
    o.request.job_id = doc["job_id"].get<std::string>();
  auto e = server::ExportStoredModel(*m, o.request);
  if (!e.ok()) {
    const Status& st = e.status();
    if (st.field() == "control_period_s") return Fail("--period: " + st.message());
    if (st.field() == "c_prefix") return Fail("--prefix: " + st.message());
    if (st.field() == "format") return Fail("--format: " + st.message());
    return Fail(o.model + ": " + st.ToString());
  }
  std::error_code ec;
  std::filesystem::create_directories(o.out, ec);
  if (ec) return Fail("cannot create " + o.out + ": " + ec.message());
  for (const deploy::ExportedFile& f : e->files) {
    const std::filesystem::path p = std::filesystem::path(o.out) / f.name;
    std::ofstream out(p, std::ios::binary | std::ios::trunc);
    out.write(f.bytes.data(), static_cast<std::streamsize>(f.bytes.size()));
    out.close();
    if (!out) return Fail("cannot write " + p.string() + ": " + std::strerror(errno));
    std::printf("%s  %zu bytes\n", p.string().c_str(), f.bytes.size());
  }
  if (e->preview_samples > 0)
    std::printf(
        "controller: %d reference samples a call, %d control periods apart, one call "
        "every %g s (%s)\n",
        e->preview_samples, e->preview_stride, e->period_s,
        deploy::PrecisionName(o.request.precision));
  else
    std::printf("model: one step every %g s (%s)\n", e->period_s,
                deploy::PrecisionName(o.request.precision));
  return kExitOk;
}

}  // namespace jointlab::cli
