// A stored model as deployable files: the glue between the stored form (model_io.h) and the
// deploy room, shared by `GET /api/v1/models/{id}/export` and `jointlab export`.
#pragma once

#include <string>

#include "jointlab/deploy/export.h"
#include "model_io.h"

namespace jointlab::server {

/// What a caller asks for; the rest comes from the stored model.
struct ModelExportRequest {
  deploy::Format format = deploy::Format::kOnnx;
  deploy::Precision precision = deploy::Precision::kDouble;
  double control_period_s = 0.0;  ///< s; 0: the period the controller was applied at, if the
                                  ///< model records it, else its step
  std::string job_id;             ///< the producing job, for the files' provenance
  std::string c_prefix;           ///< C: files' and symbols' prefix (deploy::ExportOptions)
};

/// The files of a stored "controller" or "rknn" model (kInvalidArgument naming the field when
/// the model or the request does not fit, or for a kind that cannot be exported).
Result<deploy::Export> ExportStoredModel(const ModelOutput& m, const ModelExportRequest& r);

/// A download name: "controller-ID.onnx" for one file, "controller-ID-c-double.tar" for several
/// (the C prefix in place of "controller" or "model" when one is given).
std::string ExportDownloadName(const ModelOutput& m, const ModelExportRequest& r,
                               const deploy::Export& e);

}  // namespace jointlab::server
