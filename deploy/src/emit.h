// Inside the deploy room: the emitters of each file kind, called by export.cpp once the model
// and the options have been checked.
#pragma once

#include <string>
#include <vector>

#include "jointlab/deploy/export.h"
#include "jointlab/engine/linear_neural.h"

namespace jointlab::deploy::internal {

/// What every emitter is told besides the model.
struct Provenance {
  std::string version;    ///< jointlab's version
  std::string job_id;     ///< may be empty
  std::string model_id;   ///< may be empty
  std::string unit;       ///< data unit
  double period_s = 0.0;  ///< s, the period a call is made at
  int stride = 1;         ///< controller: control periods between window samples
  Precision precision = Precision::kDouble;
  std::string c_prefix;  ///< C: the files' and symbols' prefix; "" = the kind's own
};

/// controller.onnx (checked with the ONNX checker; kInternal if it fails).
Result<std::vector<ExportedFile>> OnnxController(const engine::ControllerModel& c,
                                                 const Provenance& p);
/// model.onnx (the step) and model_init.onnx (the initial state), checked likewise.
Result<std::vector<ExportedFile>> OnnxRknn(const engine::RknnModel& m, const Provenance& p);
/// model.onnx (the twin's step) and model_init.onnx (its state after the lead) of a linear +
/// neural model, checked likewise; kInvalidArgument naming `format` for a lead of 1 sample.
Result<std::vector<ExportedFile>> OnnxLinearRknn(const engine::LinearNeuralModel& m,
                                                 const Provenance& p);
/// controller.h and controller.c.
std::vector<ExportedFile> CController(const engine::ControllerModel& c, const Provenance& p);
/// model.h and model.c.
std::vector<ExportedFile> CRknn(const engine::RknnModel& m, const Provenance& p);

/// model.h and model.c of a linear + neural model: model_init(u, y, s) from the first Lead()
/// samples and model_step(s, u) returning y_hat, the linear part's history and the correction's
/// RKNN state in a model_state struct.
std::vector<ExportedFile> CLinearRknn(const engine::LinearNeuralModel& m, const Provenance& p);

/// model.onnx (one step) and model_init.onnx (the state after the first 2 samples) of a grey-box
/// joint model, checked likewise.
Result<std::vector<ExportedFile>> OnnxJoint(const engine::JointModel& m, const Provenance& p);
/// model.h and model.c of a grey-box joint model (see ExportJoint).
std::vector<ExportedFile> CJoint(const engine::JointModel& m, const Provenance& p);

/// A weight as a C literal that reads back to the same value at the precision (shortest
/// round-trip form; float literals carry the f suffix).
std::string CLiteral(double v, Precision p);

}  // namespace jointlab::deploy::internal
