# render: plot description in, PNG bytes out. OpenGL through OSMesa (llvmpipe), text with
# FreeType, PNG with libpng; all private (no GL, FreeType or png header under include/).
# GL entry points come from libOSMesa itself: do not also link libGL (its dispatch would route
# the calls to a GLX context that does not exist).
pkg_check_modules(OSMESA REQUIRED IMPORTED_TARGET osmesa)
pkg_check_modules(FREETYPE REQUIRED IMPORTED_TARGET freetype2)
pkg_check_modules(LIBPNG REQUIRED IMPORTED_TARGET libpng)

add_library(jointlab_render STATIC
  src/plot.cpp
  src/ticks.cpp
  src/png.cpp
  src/text.cpp
  src/gl_canvas.cpp
  src/lines.cpp
  src/renderer.cpp
)
target_include_directories(jointlab_render PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(jointlab_render
  PUBLIC jointlab_common
  PRIVATE PkgConfig::OSMESA PkgConfig::FREETYPE PkgConfig::LIBPNG)

if(JOINTLAB_RENDER_DEV)
  add_executable(render_dev_tests ${PROJECT_SOURCE_DIR}/tests/render/render_test.cpp)
  target_link_libraries(render_dev_tests PRIVATE jointlab_render GTest::gtest_main)
endif()
