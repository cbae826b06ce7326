# deploy: trained models as ONNX graphs (Debian's onnx protobuf schema and checker) and as C99.
# The ONNX and protobuf headers stay in src/; the public header names only engine types.
jl_require_cmake_package(Protobuf libprotobuf-dev)
jl_require_cmake_package(ONNX libonnx-dev)

add_library(jointlab_deploy STATIC
  src/export.cpp
  src/onnx_export.cpp
  src/c_export.cpp
)
target_include_directories(jointlab_deploy PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(jointlab_deploy PUBLIC jointlab_engine PRIVATE onnx onnx_proto protobuf::libprotobuf)
