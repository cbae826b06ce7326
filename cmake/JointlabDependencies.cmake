# Dependency checks at configure time: a missing dependency stops CMake with the name of the
# Debian package that provides it (scripts/setup.sh installs them all), never the linker later.

# The Debian -dev package that gives lib<name>.so for the libraries pkg-config link lines name.
set(_jl_library_packages
  lapack=liblapack-dev blas=libblas-dev dmumps_seq=libmumps-seq-dev mumps_common_seq=libmumps-seq-dev
  gfortran=gfortran-12 quadmath=gcc-12 ipopt=coinor-libipopt-dev sqlite3=libsqlite3-dev
  OSMesa=libosmesa6-dev freetype=libfreetype-dev png16=libpng-dev z=zlib1g-dev)

function(_jl_package_of_library lib out)
  set(pkg "the Debian -dev package that provides lib${lib}.so")
  foreach(pair ${_jl_library_packages})
    string(REPLACE "=" ";" kv "${pair}")
    list(GET kv 0 k)
    list(GET kv 1 v)
    if(k STREQUAL lib)
      set(pkg "the Debian package ${v}")
    endif()
  endforeach()
  set(${out} "${pkg}" PARENT_SCOPE)
endfunction()

# jl_require_pkg(PREFIX MODULE DEBIAN_PACKAGE [GLOBAL]): pkg_check_modules(PREFIX IMPORTED_TARGET
# MODULE), then every library on the module's link line must be found now.
function(jl_require_pkg prefix module package)
  pkg_check_modules(${prefix} QUIET IMPORTED_TARGET ${ARGN} ${module})
  if(NOT ${prefix}_FOUND)
    message(FATAL_ERROR "jointlab: ${module} not found (pkg-config module '${module}'): "
                        "install the Debian package ${package} (scripts/setup.sh installs every dependency)")
  endif()
  foreach(lib IN LISTS ${prefix}_LIBRARIES)
    find_library(_jl_lib_${lib} NAMES ${lib} HINTS ${${prefix}_LIBRARY_DIRS})
    if(NOT _jl_lib_${lib})
      _jl_package_of_library(${lib} lib_package)
      message(FATAL_ERROR "jointlab: lib${lib}.so not found, which ${module} links with (-l${lib}): "
                          "install ${lib_package} (scripts/setup.sh installs every dependency)")
    endif()
  endforeach()
endfunction()

# jl_require_cmake_package(NAME DEBIAN_PACKAGE [find_package arguments...])
macro(jl_require_cmake_package name package)
  find_package(${name} ${ARGN} QUIET)
  if(NOT ${name}_FOUND)
    message(FATAL_ERROR "jointlab: ${name} not found (CMake package ${name}): "
                        "install the Debian package ${package} (scripts/setup.sh installs every dependency)")
  endif()
endmacro()
