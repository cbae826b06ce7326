#include "jointlab/engine/version.h"

#include <IpoptConfig.h>
#include <Eigen/Core>

#ifndef JOINTLAB_VERSION
#define JOINTLAB_VERSION "0.0.0"
#endif

namespace jointlab::engine {

LibraryVersions Versions() {
  return {JOINTLAB_VERSION, IPOPT_VERSION,
          std::to_string(EIGEN_WORLD_VERSION) + "." + std::to_string(EIGEN_MAJOR_VERSION) + "." +
              std::to_string(EIGEN_MINOR_VERSION)};
}

}  // namespace jointlab::engine
