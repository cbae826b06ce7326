// Internal: an offscreen OpenGL canvas on OSMesa (llvmpipe), drawn in the OSMesa buffer itself.
// Pixel coordinates are top-down (0, 0 = top-left corner of the image); Read() returns the
// pixels top row first. Anti-aliasing is the callers' business (feathered geometry).
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "jointlab/render/plot.h"
#include "jointlab/status.h"

namespace jointlab::render::internal {

/// One vertex: position in pixels, colour with alpha (interleaved, 12 bytes).
struct Vertex {
  float x, y;
  uint8_t r, g, b, a;
};

class GlCanvas {
 public:
  /// Sets LP_NUM_THREADS to 2 (unless set), creates the OSMesa context; Internal on failure.
  static Result<std::unique_ptr<GlCanvas>> Create();
  ~GlCanvas();
  GlCanvas(const GlCanvas&) = delete;
  GlCanvas& operator=(const GlCanvas&) = delete;

  /// Makes the context current on a width x height buffer (re-allocated when the size changes)
  /// and clears it to `bg`.
  Status Begin(int width, int height, Color bg);
  /// Restricts drawing to a pixel rectangle (top-down); NoClip() lifts it.
  void Clip(int x, int y, int w, int h);
  void NoClip();
  /// Blended indexed triangles (three indices each into `v`), per-vertex colour.
  void Triangles(const std::vector<Vertex>& v, const std::vector<uint32_t>& indices);
  /// Axis-aligned filled rectangle in pixels (blended).
  void Rect(float x, float y, float w, float h, Color c);
  /// Finishes drawing and copies the image out, top row first, RGBA.
  Status Read(std::vector<uint8_t>* rgba);

 private:
  GlCanvas() = default;

  void* ctx_ = nullptr;          // OSMesaContext
  std::vector<uint8_t> buffer_;  // OSMesa's colour buffer, bottom row first
  int width_ = 0, height_ = 0;
};

}  // namespace jointlab::render::internal
