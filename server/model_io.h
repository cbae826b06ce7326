// Trained models as the result document, the store and model files keep them, and back: the
// paper's RKNN, the linear + neural model and the controller network.
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "jointlab/engine/controller.h"
#include "jointlab/engine/linear_neural.h"
#include "jointlab/engine/rknn.h"
#include "jointlab/status.h"
#include "spec.h"

namespace jointlab::server {

/// A trained network as the result document and the store keep it.
struct ModelOutput {
  std::string id;               ///< assigned by the caller's store; "" until stored
  std::string kind;             ///< "rknn", "linear_rknn", "joint" or "controller"
  nlohmann::json structure;     ///< sizes and settings needed to rebuild it
  nlohmann::json scaling;       ///< signal scales
  std::vector<double> weights;  ///< all parameters, in the network's order
};

/// The stored form of each engine model; LinearNeuralToOutput records the data's unit.
ModelOutput RknnToOutput(const engine::RknnModel& m);
ModelOutput LinearNeuralToOutput(const engine::LinearNeuralModel& m, Unit unit);
/// A controller also records the data unit it works in and the control period it was applied
/// at (s), which an export takes as its defaults.
ModelOutput ControllerToOutput(const engine::ControllerModel& c, Unit unit, double control_period);
/// The grey-box joint model, with its coefficients under readable names beside the raw ones.
ModelOutput JointToOutput(const engine::JointModel& m, Unit unit);
/// Rebuilds a grey-box joint model; `unit` receives its data unit.
Result<engine::JointModel> JointFromOutput(const ModelOutput& m, Unit& unit);

/// Rebuilds engine models from their stored form (kInvalidArgument when it does not fit).
Result<engine::RknnModel> RknnFromOutput(const ModelOutput& m);
/// An identified model a controller can be trained through: an "rknn" model (radians) or a
/// "linear_rknn" model (its `unit` read from the stored scaling); `unit` receives the data unit.
Result<engine::TrainingModel> TrainingModelFromOutput(const ModelOutput& m, Unit& unit);
Result<engine::ControllerModel> ControllerFromOutput(const ModelOutput& m);
/// A model as a JSON document (the form of `GET /api/v1/models/{id}` and of model files).
nlohmann::json ModelToJson(const ModelOutput& m);
/// Parses a model document written by ModelToJson.
Result<ModelOutput> ModelFromJson(const nlohmann::json& j);

}  // namespace jointlab::server
