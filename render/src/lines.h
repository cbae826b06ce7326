// Internal: anti-aliased line geometry. Polylines in pixel coordinates become indexed
// triangles with feathered edges (opaque core, alpha ramping to 0 over 1 px), so no multisampling
// is needed; a non-finite point breaks a line, segments are clipped to a box.
#pragma once

#include <cstdint>
#include <vector>

#include "gl_canvas.h"
#include "jointlab/render/plot.h"

namespace jointlab::render::internal {

/// A point in pixels (x right, y down).
struct Pt {
  double x, y;
};

/// Indexed triangles for GlCanvas::Triangles.
struct Mesh {
  std::vector<Vertex> v;
  std::vector<uint32_t> idx;

  void clear() {
    v.clear();
    idx.clear();
  }
  uint32_t base() const { return static_cast<uint32_t>(v.size()); }
  /// Quad of the vertices a, b, c, d (in order around it).
  void Quad(uint32_t a, uint32_t b, uint32_t c, uint32_t d) {
    const uint32_t q[6] = {a, b, c, a, c, d};
    idx.insert(idx.end(), q, q + 6);
  }
};

/// Liang-Barsky: clips segment a-b to the box [x0, x1] x [y0, y1]; false when nothing is left.
bool ClipSegment(Pt* a, Pt* b, double x0, double y0, double x1, double y1);

/// A feathered rectangle from a to b, `width` px wide, square caps of width/2; a == b is a dot.
void EmitCapsule(Mesh* out, Pt a, Pt b, double width, Color c);

/// A feathered strip along the points (no two equal in a row), `width` px wide: mitred joins
/// (mitre limited to 2 x the half width), square caps of width/2.
void EmitStrip(Mesh* out, const std::vector<Pt>& p, double width, Color c);

/// Builds the triangles of a polyline from pixel points fed one by one. A non-finite point (or
/// Break()) ends a run; a run of one point is drawn as a dot. Segments are clipped to a box;
/// points closer than kMinStep to the previous one are merged (a run's last point is kept).
/// Dashed lines: dashes of max(5, 4 w) px, gaps of max(3.5, 2.5 w) px, continued across points.
class LineBuilder {
 public:
  static constexpr double kMinStep = 0.2;  // px

  LineBuilder(Mesh* out, double width, Color color, bool dashed, double x0, double y0, double x1,
              double y1);
  /// Unclipped.
  LineBuilder(Mesh* out, double width, Color color, bool dashed)
      : LineBuilder(out, width, color, dashed, -1e9, -1e9, 1e9, 1e9) {}

  void Add(Pt p);
  void Break();

 private:
  void Dot(Pt p);
  void Extend(Pt p);
  void EndPiece();
  void Segment(Pt a, Pt b);

  Mesh* out_;
  double width_;
  Color color_;
  bool dashed_;
  double x0_, y0_, x1_, y1_;
  double dash_on_ = 6.0, dash_off_ = 4.0;
  bool have_last_ = false;
  bool pending_ = false;
  Pt last_{0.0, 0.0};
  Pt pending_pt_{0.0, 0.0};
  int run_points_ = 0;
  double phase_ = 0.0;
  std::vector<Pt> piece_;
};

}  // namespace jointlab::render::internal
