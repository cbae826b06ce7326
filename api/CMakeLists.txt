# api: HTTP routes, request decoding and validation, JSON codecs, errors, the OpenAPI document,
# and the guarded connection layer in front of cpp-httplib.
jl_require_pkg(HTTPLIB cpp-httplib libcpp-httplib-dev GLOBAL)

add_library(jointlab_api STATIC
  api.cpp
  ci_reports.cpp
  codecs.cpp
  dataset_csv.cpp
  dataset_json.cpp
  dataset_handlers.cpp
  events.cpp
  errors.cpp
  guard.cpp
  http_head.cpp
  http_client.cpp
  http_conn.cpp
  http_poll.cpp
  http_server.cpp
  http_stream.cpp
  http_util.cpp
  job_handlers.cpp
  job_search.cpp
  mat_process.cpp
  openapi.cpp
  openapi_schemas.cpp
  plot_service.cpp
  process_memory.cpp
  result_handlers.cpp
  router.cpp
  server_handlers.cpp
)
target_include_directories(jointlab_api PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(jointlab_api PUBLIC jointlab_server jointlab_storage PkgConfig::HTTPLIB Threads::Threads
                                   PRIVATE jointlab_matfile)
