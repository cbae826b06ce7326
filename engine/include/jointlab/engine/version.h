// Versions of the engine and the libraries it was built with.
#pragma once

#include <string>

namespace jointlab::engine {

/// Version strings of jointlab's engine and its numerical dependencies.
struct LibraryVersions {
  std::string jointlab;
  std::string ipopt;
  std::string eigen;
};
LibraryVersions Versions();

}  // namespace jointlab::engine
