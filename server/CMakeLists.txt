# server: configuration, job specs, the spec runner (one job in this process), stored jobs (a
# job of the store: references, resolution, outcome), the worker processes and their
# supervisor.


add_library(jointlab_server STATIC
  spec_io.cpp
  spec.cpp
  metric_catalogue.cpp
  model_io.cpp
  model_export.cpp
  spec_runner.cpp
  job_common.cpp
  identify_job.cpp
  control_jobs.cpp
  plots.cpp
  study_job.cpp
  study_conductor.cpp
  stored_job.cpp
  signals.cpp
  supervisor.cpp
  worker.cpp
)
target_include_directories(jointlab_server PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(jointlab_server PUBLIC jointlab_engine jointlab_storage jointlab_render jointlab_study jointlab_deploy nlohmann_json::nlohmann_json
                                      Threads::Threads)
