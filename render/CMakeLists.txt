# render: plot description in, PNG bytes out. OpenGL through OSMesa (llvmpipe), text with
# FreeType (fonts-dejavu-core), PNG with libpng; all private: no GL, FreeType or png header
# under include/. The GL entry points come from libOSMesa itself: do not also link libGL (its
# dispatch would send the calls to a GLX context that does not exist).
jl_require_pkg(JL_RENDER_OSMESA osmesa libosmesa6-dev)
jl_require_pkg(JL_RENDER_FREETYPE freetype2 libfreetype-dev)
jl_require_pkg(JL_RENDER_PNG libpng libpng-dev)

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
  PRIVATE PkgConfig::JL_RENDER_OSMESA PkgConfig::JL_RENDER_FREETYPE PkgConfig::JL_RENDER_PNG)
