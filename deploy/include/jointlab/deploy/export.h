// The deploy room: trained engine models as files a drive or a robot controller runs, an ONNX
// graph (opset 17) or plain C99 (one function per network call, fixed-size arrays, no heap, no
// libm beyond tanh). It knows the engine's models and nothing of HTTP, SQL or the job spec; the
// ONNX protobuf headers stay inside it.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "jointlab/engine/controller.h"
#include "jointlab/engine/joint_model.h"
#include "jointlab/engine/linear_neural.h"
#include "jointlab/engine/rknn.h"
#include "jointlab/status.h"

namespace jointlab::deploy {

/// What file kind to write.
enum class Format {
  kOnnx,  ///< ONNX, opset 17, IR version 8
  kC,     ///< C99: a header and a source file
};

/// The arithmetic of the exported code: weights, inputs and outputs.
enum class Precision {
  kDouble,  ///< float64 / double
  kFloat,   ///< float32 / float
};

/// Parses "onnx" / "c" and "double" / "float" (also "float64" / "float32"); false otherwise.
bool ParseFormat(const std::string& s, Format& f);
bool ParsePrecision(const std::string& s, Precision& p);
const char* FormatName(Format f);
const char* PrecisionName(Precision p);

/// Settings of an export; the provenance fields go into the files' metadata and comments.
struct ExportOptions {
  Format format = Format::kOnnx;
  Precision precision = Precision::kDouble;
  /// s; the period the caller runs the network at: a controller's loop period (the preview
  /// stride is model step / period, a whole number >= 1); an RKNN runs at its own step, which
  /// this must equal when set. 0: the model step.
  double control_period_s = 0.0;
  std::string unit = "rad";  ///< the data unit of the signals (rad, deg, m, mm)
  std::string job_id;        ///< the job that trained the model; may be empty
  std::string model_id;      ///< the stored model's id; may be empty
  /// C only: the name of the files and the prefix of every symbol and macro ("axis1": axis1.h,
  /// axis1_step, AXIS1_WINDOW), so that several exports link into one program; [a-z][a-z0-9_]
  /// up to 32 characters. "": controller / model.
  std::string c_prefix;
  /// Every field in range; the status names the first that is not ("control_period_s").
  Status Validate() const;
};

/// One written file.
struct ExportedFile {
  std::string name;          ///< "controller.onnx", "model.c"...
  std::string content_type;  ///< "application/onnx", "text/x-c"...
  std::string bytes;         ///< the file's content
};

/// What an export produced.
struct Export {
  std::vector<ExportedFile> files;
  int preview_samples = 0;  ///< controller: N4 + 1 inputs of the window; RKNN: 0
  int preview_stride = 0;   ///< controller: control periods between window samples; RKNN: 0
  double period_s = 0.0;    ///< s; the period a call is made at
};

/// A controller network u = c(r_window): window r_k, r_{k+s}, ..., r_{k+N4 s} in the data unit,
/// s = model step / period. ONNX: input `r_window` [batch, N4 + 1], output `u` [batch, 1], the
/// scaling and (residual form) the pass-through r_k inside the graph; file controller.onnx. C:
/// controller.h + controller.c with controller_step(window) and controller_window(r, n, k, w),
/// the engine's window (samples past the end held at the last); with a c_prefix P: P.h, P.c,
/// P_step, P_window, P_WINDOW... kInvalidArgument when the
/// model or the options do not hold, naming the field.
Result<Export> ExportController(const engine::ControllerModel& c, const ExportOptions& o);

/// An RKNN as a digital twin run sample by sample at its step: the initial-state network
/// x_0 = i(z), z = [u_{k-N1} .. u_{k-1}, y_{k-N2} .. y_{k-1}] (data unit), and one step
/// (x_k, u_k) -> (x_{k+1}, y_k = h(x_k)) of eq. (4) with u held over the step. ONNX: model.onnx
/// (inputs `state` [batch, states], `u` [batch, 1]; outputs `next_state`, `y`) and
/// model_init.onnx (input `z` [batch, N1 + N2]; output `state`). C: model.h + model.c with
/// model_init(z, x) and model_step(x, u, x_next) returning y.
Result<Export> ExportRknn(const engine::RknnModel& m, const ExportOptions& o);

/// A linear + neural model (the identification of measured records) as a digital twin run sample
/// by sample at its step, from the first Lead() measured samples (u, y oldest first, data unit);
/// y_hat_k for k >= Lead() equals LinearNeuralModel::Simulate on the same record. The twin's
/// state is [u_k-1 .. u_k-n, y_lin_k-1 .. y_lin_k-n, x] (the linear part's past inputs and
/// outputs, newest first, then the correction's RKNN state when it is active). C: model.h +
/// model.c with model_init(u, y, s) and model_step(s, u_k) returning y_hat_k, the state in a
/// model_state struct. ONNX: model.onnx (inputs `state` [batch, 2n + states], `u` [batch, 1];
/// outputs `next_state`, `y`) and model_init.onnx (inputs `u`, `y` [batch, Lead()]; output
/// `state`); a model with a lead of 1 sample and an active correction exports as C only
/// (kInvalidArgument naming `format`). kInvalidArgument naming the field when the model or the
/// options do not hold.
Result<Export> ExportLinearRknn(const engine::LinearNeuralModel& m, const ExportOptions& o);

/// A grey-box joint model as a twin run sample by sample at its step, from the first Lead() (2)
/// measured samples (u, y oldest first, data unit); y_hat_k for k >= Lead() equals
/// JointModel::Simulate on the same record. C: model.h + model.c with model_init(u, y, s) and
/// model_step(s, u_k) returning y_hat_k, the state (p, v, [z], q, w, scaled) in a model_state
/// struct; libm's exp, log1p and tanh. ONNX: model.onnx (inputs `state` [batch, states], `u`
/// [batch, 1]; outputs `next_state`, `y`) and model_init.onnx (inputs `u`, `y` [batch, 2];
/// output `state`).
Result<Export> ExportJoint(const engine::JointModel& m, const ExportOptions& o);

/// The files as one POSIX ustar archive (regular files, mode 0644, mtime `mtime` unix s).
std::string TarArchive(const std::vector<ExportedFile>& files, int64_t mtime = 0);

}  // namespace jointlab::deploy
