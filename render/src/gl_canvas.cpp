// OSMesa context on a client buffer, blended vertex-array triangles, read-back with a row flip.
#include "gl_canvas.h"

#include <GL/gl.h>
#include <GL/osmesa.h>

#include <cstdlib>
#include <cstring>
#include <string>

namespace jointlab::render::internal {
namespace {

OSMesaContext Ctx(void* p) {
  return static_cast<OSMesaContext>(p);
}

}  // namespace

Result<std::unique_ptr<GlCanvas>> GlCanvas::Create() {
  // llvmpipe reads this when its screen is created (the first context of the process).
  setenv("LP_NUM_THREADS", "2", 0);
  std::unique_ptr<GlCanvas> c(new GlCanvas());
  OSMesaContext ctx = OSMesaCreateContextExt(OSMESA_RGBA, 0, 0, 0, nullptr);
  if (ctx == nullptr) return Status(StatusCode::kInternal, "OSMesaCreateContextExt failed");
  c->ctx_ = ctx;
  return c;
}

GlCanvas::~GlCanvas() {
  if (ctx_ == nullptr) return;
  if (OSMesaGetCurrentContext() == Ctx(ctx_)) OSMesaMakeCurrent(nullptr, nullptr, 0, 0, 0);
  OSMesaDestroyContext(Ctx(ctx_));
}

Status GlCanvas::Begin(int width, int height, Color bg) {
  if (width != width_ || height != height_) {
    buffer_.assign(static_cast<size_t>(width) * static_cast<size_t>(height) * 4, 0);
    width_ = width;
    height_ = height;
  }
  // Binding the buffer each call also makes this context current again if another was.
  if (!OSMesaMakeCurrent(Ctx(ctx_), buffer_.data(), GL_UNSIGNED_BYTE, width, height)) {
    width_ = height_ = 0;
    return Status(StatusCode::kInternal, "OSMesaMakeCurrent failed");
  }
  glViewport(0, 0, width, height);
  glMatrixMode(GL_PROJECTION);
  glLoadIdentity();
  glOrtho(0.0, static_cast<double>(width), static_cast<double>(height), 0.0, -1.0, 1.0);
  glMatrixMode(GL_MODELVIEW);
  glLoadIdentity();
  glDisable(GL_DEPTH_TEST);
  glDisable(GL_CULL_FACE);
  glDisable(GL_SCISSOR_TEST);
  glDisable(GL_DITHER);
  glShadeModel(GL_SMOOTH);
  glEnable(GL_BLEND);
  glBlendFunc(GL_SRC_ALPHA, GL_ONE_MINUS_SRC_ALPHA);
  glEnableClientState(GL_VERTEX_ARRAY);
  glEnableClientState(GL_COLOR_ARRAY);
  glClearColor(bg.r / 255.0f, bg.g / 255.0f, bg.b / 255.0f, 1.0f);
  glClear(GL_COLOR_BUFFER_BIT);
  return Status::Ok();
}

void GlCanvas::Clip(int x, int y, int w, int h) {
  glEnable(GL_SCISSOR_TEST);
  glScissor(x, height_ - (y + h), w < 0 ? 0 : w, h < 0 ? 0 : h);
}

void GlCanvas::NoClip() {
  glDisable(GL_SCISSOR_TEST);
}

void GlCanvas::Triangles(const std::vector<Vertex>& v, const std::vector<uint32_t>& indices) {
  if (v.empty() || indices.size() < 3) return;
  glVertexPointer(2, GL_FLOAT, sizeof(Vertex), &v[0].x);
  glColorPointer(4, GL_UNSIGNED_BYTE, sizeof(Vertex), &v[0].r);
  glDrawElements(GL_TRIANGLES, static_cast<GLsizei>(indices.size() / 3 * 3), GL_UNSIGNED_INT,
                 indices.data());
}

void GlCanvas::Rect(float x, float y, float w, float h, Color c) {
  if (w <= 0.0f || h <= 0.0f) return;
  const std::vector<Vertex> v = {{x, y, c.r, c.g, c.b, c.a},
                                 {x + w, y, c.r, c.g, c.b, c.a},
                                 {x + w, y + h, c.r, c.g, c.b, c.a},
                                 {x, y + h, c.r, c.g, c.b, c.a}};
  static const std::vector<uint32_t> kQuad = {0, 1, 2, 0, 2, 3};
  Triangles(v, kQuad);
}

Status GlCanvas::Read(std::vector<uint8_t>* rgba) {
  const size_t row = static_cast<size_t>(width_) * 4;
  std::vector<uint8_t> raw(row * static_cast<size_t>(height_));
  glDisable(GL_SCISSOR_TEST);
  glPixelStorei(GL_PACK_ALIGNMENT, 1);
  glReadPixels(0, 0, width_, height_, GL_RGBA, GL_UNSIGNED_BYTE, raw.data());
  const GLenum err = glGetError();
  if (err != GL_NO_ERROR) {
    return Status(StatusCode::kInternal, "OpenGL error " + std::to_string(err));
  }
  // GL rows come bottom-up: flip them.
  rgba->resize(raw.size());
  for (int y = 0; y < height_; ++y) {
    std::memcpy(rgba->data() + static_cast<size_t>(y) * row,
                raw.data() + static_cast<size_t>(height_ - 1 - y) * row, row);
  }
  return Status::Ok();
}

}  // namespace jointlab::render::internal
