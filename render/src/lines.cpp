// Feathered line geometry: strips with mitred joins, capsules for dashes and dots, clipping.
#include "lines.h"

#include <algorithm>
#include <cmath>

namespace jointlab::render::internal {
namespace {

// Anti-aliasing by feathering: a line of width w is opaque out to w/2 - 0.5 px from its centre
// and fades to transparent at w/2 + 0.5 px (GL interpolates the alpha in between), which
// approximates the pixel coverage. Lines thinner than 1 px keep the ramp but fade their core.
struct Profile {
  double r_in, r_out, core;
};

Profile ProfileOf(double width) {
  const double hw = width / 2.0;
  if (width >= 1.0) return {hw - 0.5, hw + 0.5, 1.0};
  return {0.0, hw + 0.5, width};
}

Vertex MakeVertex(double x, double y, Color c, double alpha) {
  return Vertex{static_cast<float>(x),
                static_cast<float>(y),
                c.r,
                c.g,
                c.b,
                static_cast<uint8_t>(std::lround(c.a * alpha))};
}

}  // namespace

// Liang-Barsky: clips segment a-b to the box; false when nothing is left.
bool ClipSegment(Pt* a, Pt* b, double x0, double y0, double x1, double y1) {
  const double dx = b->x - a->x, dy = b->y - a->y;
  double t0 = 0.0, t1 = 1.0;
  const double p[4] = {-dx, dx, -dy, dy};
  const double q[4] = {a->x - x0, x1 - a->x, a->y - y0, y1 - a->y};
  for (int i = 0; i < 4; ++i) {
    if (p[i] == 0.0) {
      if (q[i] < 0.0) return false;
      continue;
    }
    const double t = q[i] / p[i];
    if (p[i] < 0.0) {
      if (t > t1) return false;
      t0 = std::max(t0, t);
    } else {
      if (t < t0) return false;
      t1 = std::min(t1, t);
    }
  }
  const Pt a0 = *a;
  if (t1 < 1.0) *b = {a0.x + t1 * dx, a0.y + t1 * dy};
  if (t0 > 0.0) *a = {a0.x + t0 * dx, a0.y + t0 * dy};
  return true;
}

// A feathered rectangle from a to b (square caps of w/2); a == b gives a square dot.
void EmitCapsule(Mesh* out, Pt a, Pt b, double width, Color c) {
  double dx = b.x - a.x, dy = b.y - a.y;
  const double len = std::sqrt(dx * dx + dy * dy);
  if (len > 1e-9) {
    dx /= len;
    dy /= len;
  } else {
    dx = 1.0;
    dy = 0.0;
  }
  const Profile pr = ProfileOf(width);
  const double hw = width / 2.0;
  double u[4] = {-hw - 0.5, -hw + 0.5, len + hw - 0.5, len + hw + 0.5};
  if (u[1] > u[2]) u[1] = u[2] = (u[1] + u[2]) / 2.0;
  const double v[4] = {-pr.r_out, -pr.r_in, pr.r_in, pr.r_out};
  const double au[4] = {0.0, 1.0, 1.0, 0.0};
  const double av[4] = {0.0, pr.core, pr.core, 0.0};
  const uint32_t b0 = out->base();
  for (int i = 0; i < 4; ++i) {
    for (int j = 0; j < 4; ++j) {
      out->v.push_back(
          MakeVertex(a.x + dx * u[i] - dy * v[j], a.y + dy * u[i] + dx * v[j], c, au[i] * av[j]));
    }
  }
  for (uint32_t i = 0; i < 3; ++i) {
    for (uint32_t j = 0; j < 3; ++j) {
      const uint32_t k = b0 + i * 4 + j;
      out->Quad(k, k + 4, k + 5, k + 1);
    }
  }
}

// A feathered strip along the points (no two equal in a row): mitred joins, the mitre limited
// to 2 x the half width; square caps of w/2 that fade out over 1 px like the sides.
void EmitStrip(Mesh* out, const std::vector<Pt>& p, double width, Color c) {
  const size_t m = p.size();
  if (m < 2) return;
  const Profile pr = ProfileOf(width);
  const double hw = width / 2.0;
  const double rails[4] = {-pr.r_out, -pr.r_in, pr.r_in, pr.r_out};
  const double alpha[4] = {0.0, pr.core, pr.core, 0.0};
  // Cross-sections: the start cap's faded edge, one per point, the end cap's faded edge.
  auto section = [&](double cx, double cy, double ox, double oy, bool faded) {
    for (int k = 0; k < 4; ++k) {
      out->v.push_back(
          MakeVertex(cx + ox * rails[k], cy + oy * rails[k], c, faded ? 0.0 : alpha[k]));
    }
  };
  auto connect = [&]() {
    const uint32_t cur = out->base() - 4, prev = cur - 4;
    for (uint32_t k = 0; k < 3; ++k) out->Quad(prev + k, cur + k, cur + k + 1, prev + k + 1);
  };
  double pdx = 0.0, pdy = 0.0;  // direction of the segment before point i
  for (size_t i = 0; i < m; ++i) {
    double ndx = pdx, ndy = pdy;  // direction of the segment after point i
    if (i + 1 < m) {
      ndx = p[i + 1].x - p[i].x;
      ndy = p[i + 1].y - p[i].y;
      const double len = std::sqrt(ndx * ndx + ndy * ndy);
      ndx /= len;
      ndy /= len;
    }
    if (i == 0) {
      pdx = ndx;
      pdy = ndy;
    }
    // Normals (-dy, dx) of both segments; the mitre direction halves them.
    double ox = -pdy - ndy, oy = pdx + ndx;
    const double ol = std::sqrt(ox * ox + oy * oy);
    if (ol < 1e-6) {
      ox = -pdy;
      oy = pdx;
    } else {
      ox /= ol;
      oy /= ol;
      const double cosv = ox * -pdy + oy * pdx;
      const double scale = cosv > 0.5 ? 1.0 / cosv : 2.0;
      ox *= scale;
      oy *= scale;
    }
    double cx = p[i].x, cy = p[i].y;
    if (i == 0) {
      section(cx - ndx * (hw + 0.5), cy - ndy * (hw + 0.5), ox, oy, true);
      cx -= ndx * (hw - 0.5);
      cy -= ndy * (hw - 0.5);
      section(cx, cy, ox, oy, false);
      connect();
    } else if (i + 1 == m) {
      section(cx + pdx * (hw - 0.5), cy + pdy * (hw - 0.5), ox, oy, false);
      connect();
      section(cx + pdx * (hw + 0.5), cy + pdy * (hw + 0.5), ox, oy, true);
      connect();
    } else {
      section(cx, cy, ox, oy, false);
      connect();
    }
    pdx = ndx;
    pdy = ndy;
  }
}

LineBuilder::LineBuilder(Mesh* out, double width, Color color, bool dashed, double x0, double y0,
                         double x1, double y1)
    : out_(out), width_(width), color_(color), dashed_(dashed), x0_(x0), y0_(y0), x1_(x1), y1_(y1) {
  dash_on_ = std::max(5.0, 4.0 * width_);
  dash_off_ = std::max(3.5, 2.5 * width_) + width_;  // the square caps eat into the gaps
  dash_on_ -= std::min(width_, dash_on_ / 2.0);
}

void LineBuilder::Add(Pt p) {
  if (!std::isfinite(p.x) || !std::isfinite(p.y)) {
    Break();
    return;
  }
  if (!have_last_) {
    last_ = p;
    have_last_ = true;
    pending_ = false;
    run_points_ = 1;
    phase_ = 0.0;
    return;
  }
  if (std::fabs(p.x - last_.x) < kMinStep && std::fabs(p.y - last_.y) < kMinStep) {
    pending_ = true;
    pending_pt_ = p;
    return;
  }
  Segment(last_, p);
  last_ = p;
  pending_ = false;
  ++run_points_;
}

void LineBuilder::Break() {
  if (have_last_ && pending_) {
    Segment(last_, pending_pt_);
    ++run_points_;
  }
  if (have_last_ && run_points_ == 1) Dot(last_);
  EndPiece();
  have_last_ = false;
  pending_ = false;
  run_points_ = 0;
}

void LineBuilder::Dot(Pt p) {
  if (p.x < x0_ || p.x > x1_ || p.y < y0_ || p.y > y1_) return;
  EmitCapsule(out_, p, p, std::max(width_, 2.0), color_);
}

void LineBuilder::Extend(Pt p) {
  if (!piece_.empty() && std::fabs(p.x - piece_.back().x) < 1e-6 &&
      std::fabs(p.y - piece_.back().y) < 1e-6) {
    return;
  }
  piece_.push_back(p);
}

void LineBuilder::EndPiece() {
  if (piece_.size() == 1) EmitCapsule(out_, piece_[0], piece_[0], width_, color_);
  EmitStrip(out_, piece_, width_, color_);
  piece_.clear();
}

void LineBuilder::Segment(Pt a, Pt b) {
  Pt ca = a, cb = b;
  const bool visible = ClipSegment(&ca, &cb, x0_, y0_, x1_, y1_);
  const bool clipped_start = ca.x != a.x || ca.y != a.y;
  const bool clipped_end = cb.x != b.x || cb.y != b.y;
  if (!dashed_) {
    if (!visible) {
      EndPiece();
      return;
    }
    if (clipped_start) EndPiece();
    Extend(ca);
    Extend(cb);
    if (clipped_end) EndPiece();
    return;
  }
  const double full = std::hypot(b.x - a.x, b.y - a.y);
  const double period = dash_on_ + dash_off_;
  if (visible) {
    if (clipped_start) EndPiece();
    double phase = std::fmod(phase_ + std::hypot(ca.x - a.x, ca.y - a.y), period);
    const double len = std::hypot(cb.x - ca.x, cb.y - ca.y);
    const double ux = len > 0.0 ? (cb.x - ca.x) / len : 0.0;
    const double uy = len > 0.0 ? (cb.y - ca.y) / len : 0.0;
    double s = 0.0;
    while (s < len) {
      const bool on = phase < dash_on_;
      const double left = (on ? dash_on_ : period) - phase;  // of the current dash or gap
      if (!(left > 1e-9)) {
        // Rounding left (almost) nothing: step to the next dash or gap, so the loop advances.
        if (on) {
          phase = dash_on_;
        } else {
          phase = 0.0;
        }
        continue;
      }
      const double e = std::min(len, s + left);
      if (!(e > s)) break;
      if (on) {
        Extend({ca.x + ux * s, ca.y + uy * s});
        Extend({ca.x + ux * e, ca.y + uy * e});
      } else {
        EndPiece();
      }
      phase += e - s;
      s = e;
      if (phase >= period) phase -= period;
    }
    if (phase >= dash_on_) EndPiece();
    if (clipped_end) EndPiece();
  } else {
    EndPiece();
  }
  phase_ = std::fmod(phase_ + full, period);
}

}  // namespace jointlab::render::internal
