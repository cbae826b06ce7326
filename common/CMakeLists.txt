# Header-only vocabulary shared by every room: Status and Result<T>.
add_library(jointlab_common INTERFACE)
target_include_directories(jointlab_common INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/include)
