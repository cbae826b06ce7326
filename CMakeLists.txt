cmake_minimum_required(VERSION 3.20)
project(jointlab VERSION 0.1.0 LANGUAGES CXX C)  # C: the deploy room's generated code in the bench

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(JOINTLAB_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(JOINTLAB_NATIVE "Optimise for the build machine's CPU (-march=native)" OFF)
# libFuzzer targets (tests/fuzz, scripts/fuzz.sh): needs clang (Debian's clang and
# libclang-rt-14-dev); every library is built with coverage, ASan and UBSan for them.
option(JOINTLAB_FUZZ "Build the libFuzzer targets of tests/fuzz (clang)" OFF)

add_compile_options(-Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wno-sign-conversion)
if(CMAKE_BUILD_TYPE STREQUAL "Release")
  add_compile_options(-O2)
endif()
if(JOINTLAB_NATIVE)
  add_compile_options(-march=native)
endif()
if(JOINTLAB_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()
if(JOINTLAB_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "jointlab: JOINTLAB_FUZZ needs clang (-DCMAKE_CXX_COMPILER=clang++; "
                        "Debian packages clang and libclang-rt-14-dev)")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer
                      -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

include(${CMAKE_CURRENT_SOURCE_DIR}/cmake/JointlabDependencies.cmake)
jl_require_cmake_package(PkgConfig pkg-config)
jl_require_cmake_package(Eigen3 libeigen3-dev 3.3 NO_MODULE)
jl_require_cmake_package(GTest "libgtest-dev and libgmock-dev")
jl_require_cmake_package(benchmark libbenchmark-dev)
jl_require_cmake_package(Threads libc6-dev)
jl_require_cmake_package(nlohmann_json nlohmann-json3-dev 3.10)

add_subdirectory(common)
add_subdirectory(engine)
foreach(room storage render study deploy)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${room}/CMakeLists.txt)
    add_subdirectory(${room})
  endif()
endforeach()
add_subdirectory(server)
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/api/CMakeLists.txt)
  add_subdirectory(api)
endif()
add_subdirectory(bench)
add_subdirectory(cli)


enable_testing()
add_subdirectory(tests)
