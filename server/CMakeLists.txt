# server: configuration, job specs, the job runner, the command line, the job queue's worker
# processes and their supervisor.


add_library(jointlab_server STATIC
  spec_io.cpp
  spec.cpp
  metric_catalogue.cpp
  runner.cpp
  cli_run.cpp
  plots.cpp
  job_runner.cpp
  signals.cpp
  supervisor.cpp
  worker.cpp
)
target_include_directories(jointlab_server PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(jointlab_server PUBLIC jointlab_engine jointlab_storage jointlab_render nlohmann_json::nlohmann_json
                                      Threads::Threads)

# The binary is the composition root: it links the API room (api/CMakeLists.txt, processed after
# this file; CMake resolves the target name at generation time).
add_executable(jointlab main.cpp $<TARGET_OBJECTS:jointlab_bench>)
target_link_libraries(jointlab PRIVATE jointlab_server jointlab_bench_deps)
set_target_properties(jointlab PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
