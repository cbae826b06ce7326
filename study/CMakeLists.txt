# study: sweeps of a job spec over parameters and seeds (configurations, child specs, the plan
# of what to queue next, statistics, the Bayesian method's Gaussian process, the results table).
# Job specs are JSON documents here: no engine, store or HTTP.
add_library(jointlab_study STATIC
  src/study.cpp
  src/stats.cpp
  src/bayes.cpp
  src/table.cpp
)
target_include_directories(jointlab_study PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(jointlab_study PUBLIC jointlab_common Eigen3::Eigen nlohmann_json::nlohmann_json)
