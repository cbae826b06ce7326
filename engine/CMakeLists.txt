# engine: plant, references, metrics, networks, their gradients and optimisers.
# Eigen is public; Ipopt stays private (no Ipopt header under include/).
jl_require_pkg(IPOPT ipopt coinor-libipopt-dev)

add_library(jointlab_engine STATIC
  src/plant.cpp
  src/reference.cpp
  src/metrics.cpp
  src/version.cpp
  src/optimizer_ipopt.cpp
  src/optimizer_lbfgs.cpp
  src/mlp.cpp
  src/rknn.cpp
  src/identify.cpp
  src/linear_oe.cpp
  src/linear_neural.cpp
  src/joint_model.cpp
  src/joint_fit.cpp
  src/controller.cpp
  src/controller_objectives.cpp
  src/experiment.cpp
)
target_include_directories(jointlab_engine PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(jointlab_engine PUBLIC jointlab_common Eigen3::Eigen PRIVATE PkgConfig::IPOPT)
target_compile_options(jointlab_engine PRIVATE $<$<CONFIG:Release>:-O3>)
target_compile_definitions(jointlab_engine PRIVATE JOINTLAB_VERSION="${PROJECT_VERSION}")
