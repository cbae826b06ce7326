#include "jointlab/engine/mlp.h"

#include <cmath>

namespace jointlab::engine {

void InitMlp(const MlpShape& s, double* p, SplitMix64& rng, double gain_h, double gain_o) {
  MlpGradView v(s, p);
  const double sh = gain_h / std::sqrt(static_cast<double>(s.inputs));
  const double so = gain_o / std::sqrt(static_cast<double>(s.hidden));
  for (int c = 0; c < s.inputs; ++c)
    for (int r = 0; r < s.hidden; ++r) v.Wh(r, c) = sh * rng.Normal();
  v.bh.setZero();
  for (int c = 0; c < s.hidden; ++c)
    for (int r = 0; r < s.outputs; ++r) v.Wo(r, c) = so * rng.Normal();
  v.bo.setZero();
}

}  // namespace jointlab::engine
