# matfile: measured records (t, u, y) out of MATLAB files (MAT 4, 5, 7.3) through libmatio, by
# the paths of their signals (struct fields, cell elements, a matrix's row or column). Bytes in,
# double vectors or a Status out: no HTTP, SQL or engine. libmatio (and HDF5 under it) stays
# private: no matio header under include/.
add_library(jointlab_matfile STATIC
  src/mat_damage.cpp
  src/mat_frame.cpp
  src/mat_import.cpp
  src/mat_path.cpp
)
target_include_directories(jointlab_matfile PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
# zlib (zlib1g-dev, which libmatio-dev depends on): the compressed elements' checksums.
jl_require_pkg(JL_MATFILE_ZLIB zlib zlib1g-dev)
target_link_libraries(jointlab_matfile PUBLIC jointlab_common
                                       PRIVATE PkgConfig::MATIO PkgConfig::JL_MATFILE_ZLIB)
