include(GoogleTest)

# The rooms whose code runs on several threads: their tests are labelled "unit-threads" (ctest -L
# takes a regular expression: -L unit selects them with the others, -L threads alone; the
# ThreadSanitizer run of .ci/run runs -L threads, which holds the integration tests too).
set(JL_THREADED_ROOMS common_tests storage_tests study_tests server_tests api_tests)

# One test binary per room; one test file per module.
function(jointlab_room_tests name dir)
  file(GLOB srcs ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/*_test.cpp)
  if(srcs)
    add_executable(${name} ${srcs})
    target_link_libraries(${name} PRIVATE ${ARGN} GTest::gtest_main GTest::gmock)
    target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})  # support/
    set(labels unit)
    if(name IN_LIST JL_THREADED_ROOMS)
      set(labels unit-threads)
    endif()
    gtest_discover_tests(${name} DISCOVERY_TIMEOUT 120 PROPERTIES LABELS "${labels}"
                         ${JL_ROOM_TEST_PROPERTIES})
  endif()
endfunction()

# A real PostgreSQL for the store tests (tests/support/pg_cluster.sh: initdb + pg_ctl into the
# build tree on a free loopback port), started once per ctest run and stopped at its end.
set(JL_PG_DIR ${PROJECT_BINARY_DIR}/test-postgresql)
add_test(NAME PostgresClusterStart
         COMMAND bash ${PROJECT_SOURCE_DIR}/tests/support/pg_cluster.sh start ${JL_PG_DIR})
add_test(NAME PostgresClusterStop
         COMMAND bash ${PROJECT_SOURCE_DIR}/tests/support/pg_cluster.sh stop ${JL_PG_DIR})
set_tests_properties(PostgresClusterStart PROPERTIES FIXTURES_SETUP postgresql LABELS unit)
set_tests_properties(PostgresClusterStop PROPERTIES FIXTURES_CLEANUP postgresql LABELS unit)

# libFuzzer targets (scripts/fuzz.sh builds and runs them; JOINTLAB_FUZZ=ON, clang).
if(JOINTLAB_FUZZ AND TARGET jointlab_api)
  add_custom_target(fuzz_targets)
  foreach(target http_head dataset job_spec ids model study mat)
    add_executable(fuzz_${target} fuzz/fuzz_${target}.cpp)
    target_link_libraries(fuzz_${target} PRIVATE jointlab_api jointlab_server jointlab_storage)
    target_include_directories(fuzz_${target} PRIVATE ${PROJECT_SOURCE_DIR}/storage/src)
    target_link_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)
    add_dependencies(fuzz_targets fuzz_${target})
  endforeach()
  target_link_libraries(fuzz_mat PRIVATE jointlab_matfile)
endif()

# The include graph of the rooms runs downwards only (scripts/check-layers.sh).
add_test(NAME RoomLayers COMMAND bash ${PROJECT_SOURCE_DIR}/scripts/check-layers.sh)
set_tests_properties(RoomLayers PROPERTIES LABELS unit)

jointlab_room_tests(common_tests common jointlab_common)
jointlab_room_tests(engine_tests engine jointlab_engine)
if(TARGET jointlab_storage)
  set(JL_ROOM_TEST_PROPERTIES FIXTURES_REQUIRED postgresql ENVIRONMENT JOINTLAB_TEST_PG_DIR=${JL_PG_DIR})
  jointlab_room_tests(storage_tests storage jointlab_storage)
  unset(JL_ROOM_TEST_PROPERTIES)
  # The migration test builds an old schema from the store's own migration steps.
  target_include_directories(storage_tests PRIVATE ${PROJECT_SOURCE_DIR}/storage/src)
  target_compile_definitions(storage_tests PRIVATE JOINTLAB_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()
if(TARGET jointlab_render)
  jointlab_room_tests(render_tests render jointlab_render)
endif()
jointlab_room_tests(study_tests study jointlab_study)
jointlab_room_tests(matfile_tests matfile jointlab_matfile PkgConfig::MATIO)
target_compile_definitions(matfile_tests PRIVATE JOINTLAB_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
jointlab_room_tests(server_tests server jointlab_server)

# The deploy room's files against the engine: Debian's onnx checker (python3-onnx, found on an
# interpreter that imports it), ONNX Runtime (onnxruntime-web from tests/web's lock file, under
# Node) and gcc -std=c99 -Wall -Wextra -Werror. scripts/setup.sh installs them all; a missing one
# fails the tests naming it.
if(TARGET jointlab_deploy)
  set(JL_PYTHON_ONNX "")
  foreach(py /usr/bin/python3 python3)
    find_program(_jl_py NAMES ${py} NO_CACHE)
    if(_jl_py AND NOT JL_PYTHON_ONNX)
      execute_process(COMMAND ${_jl_py} -c "import onnx" RESULT_VARIABLE _jl_py_rc OUTPUT_QUIET ERROR_QUIET)
      if(_jl_py_rc EQUAL 0)
        set(JL_PYTHON_ONNX ${_jl_py})
      endif()
    endif()
    unset(_jl_py)
  endforeach()
  if(NOT JL_PYTHON_ONNX)
    set(JL_PYTHON_ONNX "python3-with-onnx-missing-install-python3-onnx")
  endif()
  find_program(JL_GCC NAMES gcc cc)
  find_program(JL_NODE NAMES node)
  if(NOT JL_NODE)
    set(JL_NODE node)
  endif()
  jointlab_room_tests(deploy_tests deploy jointlab_deploy jointlab_engine nlohmann_json::nlohmann_json ${CMAKE_DL_LIBS})
  target_include_directories(deploy_tests PRIVATE ${PROJECT_SOURCE_DIR}/deploy/src)
  target_compile_definitions(deploy_tests PRIVATE
    JOINTLAB_PYTHON_ONNX="${JL_PYTHON_ONNX}" JOINTLAB_CC="${JL_GCC}" JOINTLAB_NODE="${JL_NODE}"
    JOINTLAB_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    JOINTLAB_ORT_MODULE="${PROJECT_SOURCE_DIR}/tests/web/node_modules/onnxruntime-web/dist/ort.node.min.mjs")
endif()
if(TARGET jointlab_api)
  jointlab_room_tests(api_tests api jointlab_api)
endif()

# Command-line and integration tests drive the real binary.
file(GLOB CLI_TESTS ${CMAKE_CURRENT_SOURCE_DIR}/cli/*_test.cpp)
if(CLI_TESTS)
  add_executable(cli_tests ${CLI_TESTS})
  target_link_libraries(cli_tests PRIVATE GTest::gtest_main nlohmann_json::nlohmann_json)
  find_program(JL_CLI_GCC NAMES gcc cc)
  target_compile_definitions(cli_tests PRIVATE JOINTLAB_BINARY="$<TARGET_FILE:jointlab>"
                                               JOINTLAB_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
                                               JOINTLAB_CC="${JL_CLI_GCC}")
  add_dependencies(cli_tests jointlab)
  gtest_discover_tests(cli_tests DISCOVERY_TIMEOUT 120 PROPERTIES LABELS integration)
endif()

# Integration tests: the real `jointlab serve` on a free loopback port with a temporary database,
# driven over HTTP (httplib client and raw sockets).
file(GLOB INTEGRATION_TESTS ${CMAKE_CURRENT_SOURCE_DIR}/integration/*_test.cpp)
if(INTEGRATION_TESTS AND TARGET jointlab_api)
  add_executable(integration_tests ${INTEGRATION_TESTS})
  target_link_libraries(integration_tests PRIVATE GTest::gtest_main nlohmann_json::nlohmann_json
                                                  jointlab_storage PkgConfig::HTTPLIB Threads::Threads
                                                  PkgConfig::SQLITE3)
  # A wall-clock step for the lease tests: a preloaded shim, never linked into jointlab.
  add_library(jl_clock_shift SHARED integration/clock_shift.cpp)
  target_link_libraries(jl_clock_shift PRIVATE ${CMAKE_DL_LIBS})
  target_compile_options(jl_clock_shift PRIVATE -fno-sanitize=all)
  target_link_options(jl_clock_shift PRIVATE -fno-sanitize=all)
  # An I/O error on demand for the database's files: a preloaded shim, never linked into jointlab.
  add_library(jl_io_fault SHARED integration/io_fault.cpp)
  target_link_libraries(jl_io_fault PRIVATE ${CMAKE_DL_LIBS})
  target_compile_options(jl_io_fault PRIVATE -fno-sanitize=all)
  target_link_options(jl_io_fault PRIVATE -fno-sanitize=all)
  target_compile_definitions(integration_tests PRIVATE JOINTLAB_BINARY="$<TARGET_FILE:jointlab>"
                                                       JOINTLAB_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
                                                       JOINTLAB_CLOCK_SHIFT_LIB="$<TARGET_FILE:jl_clock_shift>"
                                                       JOINTLAB_IO_FAULT_LIB="$<TARGET_FILE:jl_io_fault>"
                                                       JOINTLAB_SEED_JOBS="$<TARGET_FILE:seed_jobs>")
  add_dependencies(integration_tests jointlab jl_clock_shift jl_io_fault seed_jobs)
  gtest_discover_tests(integration_tests DISCOVERY_TIMEOUT 120 PROPERTIES LABELS integration-threads TIMEOUT 600
                       FIXTURES_REQUIRED postgresql ENVIRONMENT JOINTLAB_TEST_PG_DIR=${JL_PG_DIR})
endif()

# Browser tests (tests/web/run.mjs): the real `jointlab serve` driven in Debian's headless
# chromium by playwright-core; the OpenAPI document checked by @redocly/cli (tests/web/
# lint_openapi.mjs). scripts/setup.sh installs chromium and the npm packages (package-lock.json).
if(TARGET jointlab_api)
  add_executable(seed_jobs web/seed_jobs.cpp)
  target_link_libraries(seed_jobs PRIVATE jointlab_server jointlab_storage)
  find_program(NODE_EXECUTABLE node)
  if(NOT NODE_EXECUTABLE)
    set(NODE_EXECUTABLE node)  # the tests then fail saying so; scripts/setup.sh installs it
  endif()
  add_test(NAME web_ui
           COMMAND ${NODE_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/web/run.mjs
                   --binary $<TARGET_FILE:jointlab> --seed $<TARGET_FILE:seed_jobs>
                   --web ${PROJECT_SOURCE_DIR}/web --out ${PROJECT_BINARY_DIR}/test-output/web)
  set_tests_properties(web_ui PROPERTIES LABELS integration TIMEOUT 900)
  add_test(NAME openapi_lint
           COMMAND ${NODE_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/web/lint_openapi.mjs
                   --binary $<TARGET_FILE:jointlab> --out ${PROJECT_BINARY_DIR}/test-output/openapi)
  set_tests_properties(openapi_lint PROPERTIES LABELS integration TIMEOUT 300)
  # The CI example (examples/ci/gate.sh, used by the GitLab and GitHub files there) end to end.
  add_test(NAME ci_example
           COMMAND ${PROJECT_SOURCE_DIR}/examples/ci/gate.sh ${PROJECT_SOURCE_DIR}/examples/ci/gate.json
                   ${PROJECT_BINARY_DIR}/test-output/ci-example)
  set_tests_properties(ci_example PROPERTIES LABELS integration TIMEOUT 300
                                             ENVIRONMENT JOINTLAB=$<TARGET_FILE:jointlab>)
endif()

# The MATLAB/Octave client (clients/matlab) against the real server, in Debian's GNU Octave
# (scripts/setup.sh installs it; without it the test fails saying so).
find_program(JL_OCTAVE NAMES octave-cli octave)
if(JL_OCTAVE)
  add_test(NAME matlab_client COMMAND ${JL_OCTAVE} --no-gui --quiet --no-window-system
                                      ${PROJECT_SOURCE_DIR}/clients/matlab/tests/test_client.m)
else()
  add_test(NAME matlab_client COMMAND sh -c "echo 'octave not found: install Debian octave (scripts/setup.sh)' >&2; exit 1")
endif()
set_tests_properties(matlab_client PROPERTIES LABELS integration TIMEOUT 300
                     ENVIRONMENT "JOINTLAB_BINARY=$<TARGET_FILE:jointlab>")

# The Python client (clients/python) against the real server.
find_program(JL_PYTHON3 NAMES python3)
if(JL_PYTHON3 AND TARGET jointlab)
  add_test(NAME python_client COMMAND ${JL_PYTHON3} -m unittest discover -s ${PROJECT_SOURCE_DIR}/clients/python/tests -v)
  set_tests_properties(python_client PROPERTIES LABELS integration TIMEOUT 300
                       ENVIRONMENT "JOINTLAB_BINARY=$<TARGET_FILE:jointlab>;PYTHONPATH=${PROJECT_SOURCE_DIR}/clients/python")
endif()
