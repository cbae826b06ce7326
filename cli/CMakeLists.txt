# cli: the `jointlab` binary and every command a user runs (run, serve, show, submit, gc, bench;
# the benchmarks themselves come from bench/). The composition root: it depends on the other rooms, none on it.
add_executable(jointlab
  bench_command.cpp
  db_command.cpp
  export_command.cpp
  gc_command.cpp
  main.cpp
  mat_import_command.cpp
  run_command.cpp
  serve_command.cpp
  show_command.cpp
  study_output.cpp
  submit_command.cpp
  worker_command.cpp
  $<TARGET_OBJECTS:jointlab_bench>
  $<TARGET_OBJECTS:jl_bench_c_double>
  $<TARGET_OBJECTS:jl_bench_c_float>
)
target_include_directories(jointlab PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/bench)
target_link_libraries(jointlab PRIVATE jointlab_api jointlab_server jointlab_matfile jointlab_bench_deps)
set_target_properties(jointlab PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
