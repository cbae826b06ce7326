# Benchmarks compiled into `jointlab bench` (an object library, so that registrations are kept).
file(GLOB BENCH_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(jointlab_bench_deps INTERFACE)
target_link_libraries(jointlab_bench_deps INTERFACE benchmark::benchmark jointlab_engine)
# job_bench.cpp runs whole jobs through the server room's job runner.
if(TARGET jointlab_server)
  target_link_libraries(jointlab_bench_deps INTERFACE jointlab_server)
else()
  list(FILTER BENCH_SOURCES EXCLUDE REGEX "job_bench\\.cpp$")
endif()
if(TARGET jointlab_render)
  target_link_libraries(jointlab_bench_deps INTERFACE jointlab_render)
else()
  list(FILTER BENCH_SOURCES EXCLUDE REGEX "render_bench\\.cpp$")
endif()

# The deploy room's C, generated at build time (codegen/) and compiled as C99 -O2 with its
# symbols renamed per precision, so that deploy_bench.cpp times the very code users get.
set(JL_CODEGEN_DIR ${CMAKE_CURRENT_BINARY_DIR}/codegen)
add_executable(bench_codegen codegen/bench_codegen.cpp)
target_link_libraries(bench_codegen PRIVATE jointlab_deploy)
add_custom_command(
  OUTPUT ${JL_CODEGEN_DIR}/double/controller.c ${JL_CODEGEN_DIR}/double/model.c
         ${JL_CODEGEN_DIR}/double/twin.c ${JL_CODEGEN_DIR}/float/controller.c
         ${JL_CODEGEN_DIR}/float/model.c ${JL_CODEGEN_DIR}/float/twin.c
  COMMAND bench_codegen ${JL_CODEGEN_DIR}
  DEPENDS bench_codegen
  COMMENT "Generating the deploy room's C for the bench")
add_custom_target(jl_bench_codegen DEPENDS ${JL_CODEGEN_DIR}/double/controller.c)
foreach(precision double float)
  set(gen ${JL_CODEGEN_DIR}/${precision})
  add_library(jl_bench_c_${precision} OBJECT ${gen}/controller.c ${gen}/model.c ${gen}/twin.c)
  set_source_files_properties(${gen}/controller.c ${gen}/model.c ${gen}/twin.c
                              PROPERTIES GENERATED TRUE)
  target_include_directories(jl_bench_c_${precision} PRIVATE ${gen})
  set_target_properties(jl_bench_c_${precision} PROPERTIES C_STANDARD 99 C_EXTENSIONS OFF)
  target_compile_options(jl_bench_c_${precision} PRIVATE -O2)
  add_dependencies(jl_bench_c_${precision} jl_bench_codegen)
  target_compile_definitions(jl_bench_c_${precision} PRIVATE
    controller_step=bench_c_${precision}_controller_step
    controller_window=bench_c_${precision}_controller_window
    model_init=bench_c_${precision}_model_init
    model_step=bench_c_${precision}_model_step
    twin_init=bench_c_${precision}_twin_init
    twin_step=bench_c_${precision}_twin_step)
endforeach()

add_library(jointlab_bench OBJECT ${BENCH_SOURCES})
target_link_libraries(jointlab_bench PRIVATE jointlab_bench_deps)
