// Renderer: layout of a figure (text metrics from FreeType), geometry of bands, grid, lines and
// legend drawn with GL, text composited into the read-back pixels, PNG out.
#include "jointlab/render/renderer.h"

#include <algorithm>
#include <cmath>
#include <string>
#include <utility>
#include <vector>

#include "gl_canvas.h"
#include "jointlab/render/png.h"
#include "jointlab/render/ticks.h"
#include "lines.h"
#include "text.h"

namespace jointlab::render {

using internal::FontStyle;
using internal::GlCanvas;
using internal::LineBuilder;
using internal::Mesh;
using internal::Pt;
using internal::TextBitmap;
using internal::TextRasterizer;

namespace {

// Sizes in output pixels.
constexpr int kPad = 10;            // outer margin of the figure
constexpr int kFigureTitlePx = 18;  // bold
constexpr int kPanelTitlePx = 14;   // bold
constexpr int kLabelPx = 13;        // axis labels
constexpr int kTickPx = 12;         // tick labels
constexpr int kLegendPx = 12;
constexpr int kTickLen = 5;
constexpr int kTickGap = 3;        // tick mark to tick label
constexpr int kPanelGap = 14;      // between stacked panels
constexpr int kLegendGap = 12;     // axes box to legend box
constexpr int kLegendInner = 6;    // legend box padding
constexpr int kLegendSample = 26;  // length of a legend line sample
constexpr uint8_t kOpaqueBandAlpha = 64;

constexpr Color kWhite{255, 255, 255, 255};
constexpr Color kBlack{0, 0, 0, 255};
constexpr Color kGrid{222, 222, 222, 255};
constexpr Color kMinorGrid{240, 240, 240, 255};
constexpr Color kTitleInk{20, 20, 20, 255};
constexpr Color kLabelInk{30, 30, 30, 255};
constexpr Color kTickInk{60, 60, 60, 255};
constexpr Color kLegendBorder{170, 170, 170, 255};

// Tick label text with a typographic minus (U+2212) for a leading "-".
std::string Typeset(std::string s) {
  if (!s.empty() && s[0] == '-') s.replace(0, 1, "\u2212");
  return s;
}

Color BandFill(Color c) {
  if (c.a == 255) c.a = kOpaqueBandAlpha;
  return c;
}

struct LegendEntry {
  std::string text;  // fitted
  bool is_band = false;
  const Series* series = nullptr;
  const Band* band = nullptr;
};

struct TextItem {
  std::string text;
  int px = 12;
  FontStyle style = FontStyle::kRegular;
  Color color;
  int x = 0, y = 0;      // top-left of the line box (of the rotated box when rotated)
  bool rotated = false;  // 90 degrees counter-clockwise (reads bottom to top)
};

// Everything drawn for one panel.
struct PanelPlan {
  PanelLayout layout;
  const Panel* panel = nullptr;
  std::vector<std::string> x_tick_text, y_tick_text;
  std::vector<double> y_minor;  // log panels: 2..9 x 10^k grid lines
  std::vector<LegendEntry> legend;
  int legend_row = 0;
};

struct FigurePlan {
  FigureLayout layout;
  std::vector<PanelPlan> panels;
  std::vector<TextItem> texts;
};

// ---- axis ranges -------------------------------------------------------------------------

bool InX(const Panel& p, double x) {
  return !p.x_range || (x >= p.x_range->lo && x <= p.x_range->hi);
}

bool Usable(const Panel& p, double x, double y) {
  return std::isfinite(x) && std::isfinite(y) && (!p.log_y || y > 0.0);
}

// A range that can be drawn and ticked: an empty or vanishing one (narrower than 1e-9 of its
// magnitude, i.e. close to double precision) is widened around its centre.
AxisRange Widen(double lo, double hi) {
  const double mag = std::max(std::fabs(lo), std::fabs(hi));
  if (hi - lo > mag * 1e-9) return {lo, hi};
  const double mid = lo + (hi - lo) / 2.0;
  const double d = mid != 0.0 ? std::fabs(mid) * 0.1 : 0.5;
  return {mid - d, mid + d};
}

AxisRange XRangeOf(const Panel& p) {
  if (p.x_range) return *p.x_range;
  double lo = INFINITY, hi = -INFINITY;
  for (const Series& s : p.series) {
    for (size_t i = 0; i < s.x.size(); ++i) {
      if (!Usable(p, s.x[i], s.y[i])) continue;
      lo = std::min(lo, s.x[i]);
      hi = std::max(hi, s.x[i]);
    }
  }
  for (const Band& b : p.bands) {
    lo = std::min(lo, b.x0);
    hi = std::max(hi, b.x1);
  }
  if (!(lo <= hi)) return {0.0, 1.0};
  AxisRange r = Widen(lo, hi);
  if (!std::isfinite(r.hi - r.lo)) r = {-1e307, 1e307};
  return r;
}

AxisRange YRangeOf(const Panel& p) {
  if (p.y_range) return *p.y_range;
  double lo = INFINITY, hi = -INFINITY;
  for (const Series& s : p.series) {
    for (size_t i = 0; i < s.y.size(); ++i) {
      if (!Usable(p, s.x[i], s.y[i]) || !InX(p, s.x[i])) continue;
      lo = std::min(lo, s.y[i]);
      hi = std::max(hi, s.y[i]);
    }
  }
  if (!(lo <= hi)) return p.log_y ? AxisRange{1.0, 10.0} : AxisRange{0.0, 1.0};
  if (p.log_y) {
    double l0 = std::log10(lo), l1 = std::log10(hi);
    if (l1 - l0 > 1e-6) {
      const double m = 0.05 * (l1 - l0);
      l0 -= m;
      l1 += m;
    } else {
      l0 -= 0.5;
      l1 += 0.5;
    }
    return {std::pow(10.0, l0), std::pow(10.0, l1)};
  }
  AxisRange r = Widen(lo, hi);
  const double m = 0.05 * (r.hi - r.lo);
  r = {r.lo - m, r.hi + m};
  if (!std::isfinite(r.hi - r.lo)) r = {-1e307, 1e307};
  return r;
}

// ---- text compositing --------------------------------------------------------------------

inline void BlendPixel(uint8_t* px, Color c, unsigned cov) {
  const unsigned a = cov * c.a / 255u;
  if (a == 0) return;
  const unsigned ia = 255u - a;
  px[0] = static_cast<uint8_t>((px[0] * ia + c.r * a + 127u) / 255u);
  px[1] = static_cast<uint8_t>((px[1] * ia + c.g * a + 127u) / 255u);
  px[2] = static_cast<uint8_t>((px[2] * ia + c.b * a + 127u) / 255u);
}

void Composite(const TextBitmap& bmp, const TextItem& t, int width, int height,
               std::vector<uint8_t>* rgba) {
  // Text box origin: the bitmap has a 1-px margin left of the pen (origin_x).
  for (int by = 0; by < bmp.h; ++by) {
    for (int bx = 0; bx < bmp.w; ++bx) {
      const unsigned cov = bmp.coverage[static_cast<size_t>(by) * static_cast<size_t>(bmp.w) +
                                        static_cast<size_t>(bx)];
      if (cov == 0) continue;
      int x, y;
      if (t.rotated) {
        x = t.x + by;
        y = t.y + (bmp.w - 1 - bx) - bmp.origin_x;
      } else {
        x = t.x + bx - bmp.origin_x;
        y = t.y + by;
      }
      if (x < 0 || y < 0 || x >= width || y >= height) continue;
      BlendPixel(
          rgba->data() +
              (static_cast<size_t>(y) * static_cast<size_t>(width) + static_cast<size_t>(x)) * 4,
          t.color, cov);
    }
  }
}

}  // namespace

// ---- PanelLayout ---------------------------------------------------------------------------

double PanelLayout::XToPixel(double x_data) const {
  const double t = (x_data - x.lo) / (x.hi - x.lo);
  return plot.x + 0.5 + t * (plot.w - 1);
}

double PanelLayout::YToPixel(double y_data) const {
  double t;
  if (log_y) {
    t = y_data > 0.0
            ? (std::log10(y_data) - std::log10(y.lo)) / (std::log10(y.hi) - std::log10(y.lo))
            : -INFINITY;
  } else {
    t = (y_data - y.lo) / (y.hi - y.lo);
  }
  return plot.y + 0.5 + (1.0 - t) * (plot.h - 1);
}

// ---- Renderer ------------------------------------------------------------------------------

struct Renderer::Impl {
  RendererOptions options;
  std::unique_ptr<TextRasterizer> text;
  std::unique_ptr<GlCanvas> canvas;
  std::vector<uint8_t> pixels;

  int LineH(int px, FontStyle s = FontStyle::kRegular) { return text->LineHeight(px, s); }
  int TextW(const std::string& s, int px, FontStyle st = FontStyle::kRegular) {
    return text->Width(s, px, st);
  }

  // Ticks and their labels for a plot extent; target shrinks until labels do not collide.
  void YTicks(PanelPlan* pp) {
    PanelLayout& L = pp->layout;
    const int lh = LineH(kTickPx);
    int target = std::clamp(L.plot.h / 36, 3, 10);
    for (;; --target) {
      L.y_ticks = L.log_y ? LogTicks(L.y.lo, L.y.hi, target) : NiceTicks(L.y.lo, L.y.hi, target);
      if (target <= 2 || L.y_ticks.size() < 2) break;
      const double gap = std::fabs(L.YToPixel(L.y_ticks[1]) - L.YToPixel(L.y_ticks[0]));
      if (gap >= lh + 2) break;
    }
    pp->y_tick_text.clear();
    const bool decades = L.log_y && L.y_ticks.size() >= 2 &&
                         std::fabs(std::log10(L.y_ticks[1] / L.y_ticks[0]) -
                                   std::round(std::log10(L.y_ticks[1] / L.y_ticks[0]))) < 1e-9 &&
                         std::round(std::log10(L.y_ticks[1] / L.y_ticks[0])) >= 1.0;
    const double step = L.y_ticks.size() >= 2 ? L.y_ticks[1] - L.y_ticks[0] : 1.0;
    for (double v : L.y_ticks) {
      pp->y_tick_text.push_back(Typeset(L.log_y ? FormatLogTick(v) : FormatTick(v, step)));
    }
    pp->y_minor.clear();
    if (decades && std::log10(L.y_ticks[1] / L.y_ticks[0]) > 1.5) {
      // Every n-th decade labelled: unlabelled decades get minor lines.
      const int k0 = static_cast<int>(std::ceil(std::log10(L.y.lo) - 1e-9));
      const int k1 = static_cast<int>(std::floor(std::log10(L.y.hi) + 1e-9));
      for (int k = k0; k <= k1; ++k) {
        const double v = std::pow(10.0, k);
        if (std::find_if(L.y_ticks.begin(), L.y_ticks.end(), [v](double t) {
              return std::fabs(t - v) <= 1e-9 * v;
            }) == L.y_ticks.end()) {
          pp->y_minor.push_back(v);
        }
      }
    } else if (decades && std::fabs(std::log10(L.y_ticks[1] / L.y_ticks[0]) - 1.0) < 1e-9) {
      // Minor lines at 2..9 x 10^k where a decade is tall, at 2 and 5 where it is not.
      const double decade_px = std::fabs(L.YToPixel(L.y_ticks[1]) - L.YToPixel(L.y_ticks[0]));
      if (decade_px >= 30.0) {
        const bool all = decade_px >= 90.0;
        const int k0 = static_cast<int>(std::floor(std::log10(L.y.lo)));
        const int k1 = static_cast<int>(std::ceil(std::log10(L.y.hi)));
        for (int k = k0; k <= k1; ++k) {
          for (int m = 2; m <= 9; ++m) {
            if (!all && m != 2 && m != 5) continue;
            const double v = m * std::pow(10.0, k);
            if (v > L.y.lo && v < L.y.hi) pp->y_minor.push_back(v);
          }
        }
      }
    }
  }

  void XTicks(PanelPlan* pp) {
    PanelLayout& L = pp->layout;
    int target = std::clamp(L.plot.w / 100, 2, 12);
    for (;; --target) {
      L.x_ticks = NiceTicks(L.x.lo, L.x.hi, target);
      const double step = L.x_ticks.size() >= 2 ? L.x_ticks[1] - L.x_ticks[0] : 1.0;
      pp->x_tick_text.clear();
      int widest = 0;
      for (double v : L.x_ticks) {
        pp->x_tick_text.push_back(Typeset(FormatTick(v, step)));
        widest = std::max(widest, TextW(pp->x_tick_text.back(), kTickPx));
      }
      if (target <= 2 || L.x_ticks.size() < 2) break;
      const double gap = L.XToPixel(L.x_ticks[1]) - L.XToPixel(L.x_ticks[0]);
      if (gap >= widest + 14) break;
    }
  }

  FigurePlan Plan(const PlotSpec& spec) {
    FigurePlan fp;
    FigureLayout& F = fp.layout;
    F.width = spec.width;
    F.height = spec.height;
    const int W = spec.width, H = spec.height;
    const int n = static_cast<int>(spec.panels.size());

    // Figure title.
    int top = kPad;
    if (!spec.title.empty()) {
      const std::string t = text->Fit(spec.title, kFigureTitlePx, FontStyle::kBold, W - 2 * kPad);
      const int tw = TextW(t, kFigureTitlePx, FontStyle::kBold);
      const int th = LineH(kFigureTitlePx, FontStyle::kBold);
      F.title = {(W - tw) / 2, top, tw, th};
      fp.texts.push_back({t, kFigureTitlePx, FontStyle::kBold, kTitleInk, F.title.x, F.title.y});
      top += th + 8;
    }

    // Legend column width (shared by all panels so that their x axes line up).
    const int legend_label_max = std::max(40, W / 4);
    int legend_text_w = 0;
    fp.panels.resize(spec.panels.size());
    for (int i = 0; i < n; ++i) {
      PanelPlan& pp = fp.panels[static_cast<size_t>(i)];
      pp.panel = &spec.panels[static_cast<size_t>(i)];
      for (const Series& s : pp.panel->series) {
        if (s.label.empty()) continue;
        LegendEntry e;
        e.text = text->Fit(s.label, kLegendPx, FontStyle::kRegular, legend_label_max);
        e.series = &s;
        pp.legend.push_back(e);
      }
      for (const Band& b : pp.panel->bands) {
        if (b.label.empty()) continue;
        LegendEntry e;
        e.text = text->Fit(b.label, kLegendPx, FontStyle::kRegular, legend_label_max);
        e.is_band = true;
        e.band = &b;
        pp.legend.push_back(e);
      }
      for (const LegendEntry& e : pp.legend)
        legend_text_w = std::max(legend_text_w, TextW(e.text, kLegendPx));
    }
    const int legend_box_w =
        legend_text_w > 0 ? 2 * kLegendInner + kLegendSample + 8 + legend_text_w : 0;
    const int right = kPad + (legend_box_w > 0 ? kLegendGap + legend_box_w : 14);

    // Vertical partition.
    const int tick_lh = LineH(kTickPx);
    const int label_lh = LineH(kLabelPx);
    const int ptitle_lh = LineH(kPanelTitlePx, FontStyle::kBold);
    const int avail = H - top - kPad - (n - 1) * kPanelGap;
    const int panel_h = std::max(1, avail / n);
    bool any_y_label = false;
    for (int i = 0; i < n; ++i) {
      PanelPlan& pp = fp.panels[static_cast<size_t>(i)];
      const Panel& p = *pp.panel;
      PanelLayout& L = pp.layout;
      const int py = top + i * (panel_h + kPanelGap);
      const int title_h = p.title.empty() ? 0 : ptitle_lh + 4;
      const int bottom_h = kTickLen + kTickGap + tick_lh + (p.x_label.empty() ? 0 : 3 + label_lh);
      L.plot.y = py + title_h;
      L.plot.h = std::max(8, panel_h - title_h - bottom_h);
      L.log_y = p.log_y;
      L.x = XRangeOf(p);
      L.y = YRangeOf(p);
      if (!p.y_label.empty()) any_y_label = true;
      YTicks(&pp);
    }

    // Left margin from the widest y tick label of all panels.
    int ytick_w = 0;
    for (const PanelPlan& pp : fp.panels) {
      for (const std::string& s : pp.y_tick_text) ytick_w = std::max(ytick_w, TextW(s, kTickPx));
    }
    const int left = kPad + (any_y_label ? label_lh + 6 : 0) + ytick_w + kTickGap + kTickLen;
    const int plot_w = std::max(8, W - left - right);

    for (int i = 0; i < n; ++i) {
      PanelPlan& pp = fp.panels[static_cast<size_t>(i)];
      const Panel& p = *pp.panel;
      PanelLayout& L = pp.layout;
      L.plot.x = left;
      L.plot.w = plot_w;
      XTicks(&pp);
      const int cx = L.plot.x + L.plot.w / 2;
      const int cy = L.plot.y + L.plot.h / 2;
      if (!p.title.empty()) {
        const std::string t = text->Fit(p.title, kPanelTitlePx, FontStyle::kBold, plot_w);
        const int tw = TextW(t, kPanelTitlePx, FontStyle::kBold);
        L.title = {cx - tw / 2, L.plot.y - ptitle_lh - 4, tw, ptitle_lh};
        fp.texts.push_back({t, kPanelTitlePx, FontStyle::kBold, kTitleInk, L.title.x, L.title.y});
      }
      if (!p.x_label.empty()) {
        const std::string t = text->Fit(p.x_label, kLabelPx, FontStyle::kRegular, plot_w);
        const int tw = TextW(t, kLabelPx);
        L.x_label = {cx - tw / 2, L.plot.y + L.plot.h + kTickLen + kTickGap + tick_lh + 3, tw,
                     label_lh};
        fp.texts.push_back({t, kLabelPx, FontStyle::kRegular, kLabelInk, L.x_label.x, L.x_label.y});
      }
      if (!p.y_label.empty()) {
        const std::string t = text->Fit(p.y_label, kLabelPx, FontStyle::kRegular, L.plot.h);
        const int tw = TextW(t, kLabelPx);
        L.y_label = {kPad, cy - tw / 2, label_lh, tw};
        TextItem item{t, kLabelPx, FontStyle::kRegular, kLabelInk, L.y_label.x, L.y_label.y};
        item.rotated = true;
        fp.texts.push_back(item);
      }
      // Tick labels.
      for (size_t k = 0; k < L.x_ticks.size(); ++k) {
        const std::string& s = pp.x_tick_text[k];
        const int tw = TextW(s, kTickPx);
        const double px = std::floor(L.XToPixel(L.x_ticks[k])) + 0.5;
        int x = static_cast<int>(std::lround(px - tw / 2.0));
        x = std::clamp(x, 0, std::max(0, W - tw));
        fp.texts.push_back({s, kTickPx, FontStyle::kRegular, kTickInk, x,
                            L.plot.y + L.plot.h + kTickLen + kTickGap});
      }
      for (size_t k = 0; k < L.y_ticks.size(); ++k) {
        const std::string& s = pp.y_tick_text[k];
        const int tw = TextW(s, kTickPx);
        const double py = std::floor(L.YToPixel(L.y_ticks[k])) + 0.5;
        fp.texts.push_back({s, kTickPx, FontStyle::kRegular, kTickInk,
                            L.plot.x - kTickLen - kTickGap - tw,
                            static_cast<int>(std::lround(py - tick_lh / 2.0))});
      }
      // Legend.
      if (!pp.legend.empty()) {
        const int row = LineH(kLegendPx) + 4;
        pp.legend_row = row;
        const int panel_bottom = L.plot.y + L.plot.h + kTickLen + kTickGap + tick_lh;
        const int max_rows = std::max(1, (panel_bottom - L.plot.y - 2 * kLegendInner) / row);
        if (static_cast<int>(pp.legend.size()) > max_rows)
          pp.legend.resize(static_cast<size_t>(max_rows));
        L.legend = {L.plot.x + L.plot.w + kLegendGap, L.plot.y, legend_box_w,
                    2 * kLegendInner + static_cast<int>(pp.legend.size()) * row - 4};
        for (size_t k = 0; k < pp.legend.size(); ++k) {
          fp.texts.push_back({pp.legend[k].text, kLegendPx, FontStyle::kRegular, kLabelInk,
                              L.legend.x + kLegendInner + kLegendSample + 8,
                              L.legend.y + kLegendInner + static_cast<int>(k) * row});
        }
      }
      F.panels.push_back(L);
    }
    return fp;
  }

  void DrawPanel(const PanelPlan& pp) {
    const PanelLayout& L = pp.layout;
    const Panel& p = *pp.panel;
    const PixelRect& r = pp.layout.plot;
    const float fx = static_cast<float>(r.x), fy = static_cast<float>(r.y);
    const float fw = static_cast<float>(r.w), fh = static_cast<float>(r.h);
    Mesh tri;
    // Inside the frame.
    canvas->Clip(r.x + 1, r.y + 1, r.w - 2, r.h - 2);
    for (const Band& b : p.bands) {
      // Whole pixels, so the band's edges are sharp.
      const double a = std::round(
          std::clamp(L.XToPixel(b.x0), static_cast<double>(r.x), static_cast<double>(r.x + r.w)));
      const double e = std::round(
          std::clamp(L.XToPixel(b.x1), static_cast<double>(r.x), static_cast<double>(r.x + r.w)));
      canvas->Rect(static_cast<float>(a), fy, static_cast<float>(e - a), fh, BandFill(b.color));
    }
    for (double v : pp.y_minor) {
      canvas->Rect(fx, static_cast<float>(std::floor(L.YToPixel(v))), fw, 1.0f, kMinorGrid);
    }
    for (double v : L.x_ticks) {
      canvas->Rect(static_cast<float>(std::floor(L.XToPixel(v))), fy, 1.0f, fh, kGrid);
    }
    for (double v : L.y_ticks) {
      canvas->Rect(fx, static_cast<float>(std::floor(L.YToPixel(v))), fw, 1.0f, kGrid);
    }
    for (const Series& s : p.series) {
      tri.clear();
      const double m = s.width_px + 2.0;
      LineBuilder lb(&tri, s.width_px, s.color, s.dashed, r.x - m, r.y - m, r.x + r.w + m,
                     r.y + r.h + m);
      for (size_t i = 0; i < s.x.size(); ++i) {
        if (!Usable(p, s.x[i], s.y[i])) {
          lb.Break();
          continue;
        }
        lb.Add({L.XToPixel(s.x[i]), L.YToPixel(s.y[i])});
      }
      lb.Break();
      canvas->Triangles(tri.v, tri.idx);
    }
    canvas->NoClip();
    // Frame and tick marks.
    canvas->Rect(fx, fy, fw, 1.0f, kBlack);
    canvas->Rect(fx, fy + fh - 1.0f, fw, 1.0f, kBlack);
    canvas->Rect(fx, fy, 1.0f, fh, kBlack);
    canvas->Rect(fx + fw - 1.0f, fy, 1.0f, fh, kBlack);
    for (double v : L.x_ticks) {
      canvas->Rect(static_cast<float>(std::floor(L.XToPixel(v))), fy + fh, 1.0f,
                   static_cast<float>(kTickLen), kBlack);
    }
    for (double v : L.y_ticks) {
      canvas->Rect(fx - static_cast<float>(kTickLen), static_cast<float>(std::floor(L.YToPixel(v))),
                   static_cast<float>(kTickLen), 1.0f, kBlack);
    }
    // Legend box and samples.
    if (!pp.legend.empty()) {
      const PixelRect& g = L.legend;
      const float gx = static_cast<float>(g.x), gy = static_cast<float>(g.y);
      const float gw = static_cast<float>(g.w), gh = static_cast<float>(g.h);
      canvas->Rect(gx, gy, gw, gh, kLegendBorder);
      canvas->Rect(gx + 1.0f, gy + 1.0f, gw - 2.0f, gh - 2.0f, kWhite);
      const int lh = LineH(kLegendPx);
      for (size_t k = 0; k < pp.legend.size(); ++k) {
        const LegendEntry& e = pp.legend[k];
        const double row_top = g.y + kLegendInner + static_cast<double>(k) * pp.legend_row;
        const double cy = row_top + lh / 2.0;
        const double sx0 = g.x + kLegendInner, sx1 = sx0 + kLegendSample;
        if (e.is_band) {
          const Color fill = BandFill(e.band->color);
          Color edge = fill;
          edge.a = static_cast<uint8_t>(std::min(255, fill.a * 2 + 40));
          canvas->Rect(static_cast<float>(sx0), static_cast<float>(cy - 5.0), kLegendSample, 10.0f,
                       fill);
          canvas->Rect(static_cast<float>(sx0), static_cast<float>(cy - 5.0), kLegendSample, 1.0f,
                       edge);
          canvas->Rect(static_cast<float>(sx0), static_cast<float>(cy + 4.0), kLegendSample, 1.0f,
                       edge);
        } else {
          tri.clear();
          const double w = std::min(4.0, static_cast<double>(e.series->width_px) + 0.5);
          LineBuilder lb(&tri, w, e.series->color, e.series->dashed);
          lb.Add({sx0 + w / 2.0, cy});
          lb.Add({sx1 - w / 2.0, cy});
          lb.Break();
          canvas->Triangles(tri.v, tri.idx);
        }
      }
    }
  }

  Result<std::vector<uint8_t>> Render(const PlotSpec& spec) {
    JL_RETURN_IF_ERROR(spec.Validate());
    const FigurePlan fp = Plan(spec);
    JL_RETURN_IF_ERROR(canvas->Begin(spec.width, spec.height, kWhite));
    for (const PanelPlan& pp : fp.panels) DrawPanel(pp);
    JL_RETURN_IF_ERROR(canvas->Read(&pixels));
    for (size_t i = 3; i < pixels.size(); i += 4) pixels[i] = 255;
    for (const TextItem& t : fp.texts) {
      const TextBitmap bmp = text->Rasterize(t.text, t.px, t.style);
      Composite(bmp, t, spec.width, spec.height, &pixels);
    }
    Image img;
    img.width = spec.width;
    img.height = spec.height;
    img.rgba.swap(pixels);
    Result<std::vector<uint8_t>> png = EncodePng(img, options.png_compression_level);
    pixels.swap(img.rgba);  // keep the buffer for the next call
    return png;
  }
};

Renderer::Renderer(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Renderer::~Renderer() = default;

Result<std::unique_ptr<Renderer>> Renderer::Create(const RendererOptions& options) {
  if (options.png_compression_level < 0 || options.png_compression_level > 9) {
    return Status::Invalid("png_compression_level", "must be in 0..9");
  }
  auto impl = std::make_unique<Impl>();
  impl->options = options;
  Result<std::unique_ptr<TextRasterizer>> text =
      TextRasterizer::Create(options.font_path, options.bold_font_path);
  if (!text.ok()) return text.status();
  impl->text = std::move(text).value();
  Result<std::unique_ptr<GlCanvas>> canvas = GlCanvas::Create();
  if (!canvas.ok()) return canvas.status();
  impl->canvas = std::move(canvas).value();
  return std::unique_ptr<Renderer>(new Renderer(std::move(impl)));
}

Result<std::vector<uint8_t>> Renderer::RenderPng(const PlotSpec& spec) {
  return impl_->Render(spec);
}

Result<FigureLayout> Renderer::ComputeLayout(const PlotSpec& spec) {
  JL_RETURN_IF_ERROR(spec.Validate());
  return impl_->Plan(spec).layout;
}

}  // namespace jointlab::render
