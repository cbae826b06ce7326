# server: configuration, job specs, the job runner, the command line (and later the queue,
# the workers and their supervisor).


add_library(jointlab_server STATIC
  spec_io.cpp
  spec.cpp
  runner.cpp
  cli_run.cpp
)
target_include_directories(jointlab_server PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(jointlab_server PUBLIC jointlab_engine nlohmann_json::nlohmann_json)

add_executable(jointlab main.cpp $<TARGET_OBJECTS:jointlab_bench>)
target_link_libraries(jointlab PRIVATE jointlab_server jointlab_bench_deps)
set_target_properties(jointlab PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
