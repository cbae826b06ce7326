// render: PlotSpec validation, ticks, PNG round trip, and rendered pixels (lines where the data
// says, text in the title and label boxes, log axes, determinism).
#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <string>
#include <vector>

#include "jointlab/render/plot.h"
#include "jointlab/render/png.h"
#include "jointlab/render/renderer.h"
#include "jointlab/render/ticks.h"

#if defined(__SANITIZE_ADDRESS__)
// Mesa's OSMesa keeps its framebuffer records in a global list it never frees (a fixed few
// hundred bytes per process, not per render): not ours to fix, so LeakSanitizer is told.
extern "C" const char* __lsan_default_suppressions() {
  return "leak:libOSMesa.so\n";
}
#endif

namespace jointlab::render {
namespace {

constexpr Color kRed{255, 0, 0, 255};
constexpr Color kBlue{0, 0, 255, 255};

bool IsRed(Color c) {
  return c.r > 200 && c.g < 70 && c.b < 70;
}
bool IsDark(Color c) {
  return c.r + c.g + c.b < 3 * 110;
}
bool IsWhite(Color c) {
  return c.r == 255 && c.g == 255 && c.b == 255;
}

// Pixels of `img` inside `r` (clipped to the image) for which pred holds.
template <typename Pred>
int Count(const Image& img, PixelRect r, Pred pred) {
  int n = 0;
  for (int y = std::max(0, r.y); y < std::min(img.height, r.y + r.h); ++y) {
    for (int x = std::max(0, r.x); x < std::min(img.width, r.x + r.w); ++x) {
      if (pred(img.At(x, y))) ++n;
    }
  }
  return n;
}

int Area(PixelRect r) {
  return r.w * r.h;
}

Series Line(std::vector<double> x, std::vector<double> y, Color c, float width = 2.0f) {
  Series s;
  s.x = std::move(x);
  s.y = std::move(y);
  s.color = c;
  s.width_px = width;
  return s;
}

// One panel on [0, 1] x [0, 1] with the given series, no labels.
PlotSpec UnitPanel(std::vector<Series> series, int width = 600, int height = 400) {
  PlotSpec spec;
  spec.width = width;
  spec.height = height;
  Panel p;
  p.x_range = AxisRange{0.0, 1.0};
  p.y_range = AxisRange{0.0, 1.0};
  p.series = std::move(series);
  spec.panels.push_back(std::move(p));
  return spec;
}

PlotSpec Labelled() {
  PlotSpec spec = UnitPanel({Line({0, 1}, {0.2, 0.8}, kBlue)});
  spec.title = "Tracking of joint 1";
  spec.panels[0].title = "Reference and arm";
  spec.panels[0].x_label = "time [s]";
  spec.panels[0].y_label = "angle [deg]";
  spec.panels[0].series[0].label = "arm angle";
  return spec;
}

class RenderTest : public ::testing::Test {
 protected:
  // One renderer (one GL context) for the whole binary, as in a process.
  static void SetUpTestSuite() {
    auto r = Renderer::Create();
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    renderer_ = std::move(r).value().release();
  }
  static void TearDownTestSuite() {
    delete renderer_;
    renderer_ = nullptr;
  }
  void SetUp() override { ASSERT_NE(renderer_, nullptr); }

  static std::vector<uint8_t> Png(const PlotSpec& spec) {
    auto png = renderer_->RenderPng(spec);
    EXPECT_TRUE(png.ok()) << png.status().ToString();
    return png.ok() ? *png : std::vector<uint8_t>{};
  }
  static Image Render(const PlotSpec& spec) {
    auto img = DecodePng(Png(spec));
    EXPECT_TRUE(img.ok()) << img.status().ToString();
    return img.ok() ? *img : Image{};
  }
  static FigureLayout Layout(const PlotSpec& spec) {
    auto l = renderer_->ComputeLayout(spec);
    EXPECT_TRUE(l.ok()) << l.status().ToString();
    return l.ok() ? *l : FigureLayout{};
  }

  static Renderer* renderer_;
};

Renderer* RenderTest::renderer_ = nullptr;

// ---- validation ----------------------------------------------------------------------------

PlotSpec ValidSpec() {
  return UnitPanel({Line({0, 1}, {0, 1}, kRed)});
}

void ExpectInvalid(const PlotSpec& spec, const std::string& field) {
  const Status st = spec.Validate();
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument) << field;
  EXPECT_EQ(st.field(), field) << st.ToString();
}

TEST(PlotSpecTest, ValidSpecPasses) {
  EXPECT_TRUE(ValidSpec().Validate().ok());
}

TEST(PlotSpecTest, RejectsBadSizes) {
  for (int w : {0, -5, 63, 4097}) {
    PlotSpec s = ValidSpec();
    s.width = w;
    ExpectInvalid(s, "width");
  }
  for (int h : {0, -1, 4097, 100000}) {
    PlotSpec s = ValidSpec();
    s.height = h;
    ExpectInvalid(s, "height");
  }
  PlotSpec s = ValidSpec();
  s.width = 4096;
  s.height = 64;
  EXPECT_TRUE(s.Validate().ok());
}

TEST(PlotSpecTest, RejectsEmptyPanels) {
  PlotSpec s = ValidSpec();
  s.panels.clear();
  ExpectInvalid(s, "panels");
}

TEST(PlotSpecTest, RejectsMismatchedLengthsNamingTheField) {
  PlotSpec s = ValidSpec();
  s.panels.push_back(s.panels[0]);
  s.panels[1].series[0].y.push_back(2.0);
  ExpectInvalid(s, "panels[1].series[0].y");
  EXPECT_NE(s.Validate().ToString().find("as many values as x"), std::string::npos);
}

TEST(PlotSpecTest, RejectsLogWithNonPositiveDataOnly) {
  PlotSpec s = ValidSpec();
  s.panels[0].y_range.reset();
  s.panels[0].log_y = true;
  s.panels[0].series[0].y = {0.0, -3.0};
  ExpectInvalid(s, "panels[0].log_y");
  s.panels[0].series[0].y = {0.0, 3.0};  // one positive value is drawable
  EXPECT_TRUE(s.Validate().ok());
  s.panels[0].y_range = AxisRange{0.0, 10.0};
  ExpectInvalid(s, "panels[0].y_range.lo");
}

TEST(PlotSpecTest, RejectsOtherBadFields) {
  PlotSpec s = ValidSpec();
  s.panels[0].series[0].width_px = 0.0f;
  ExpectInvalid(s, "panels[0].series[0].width_px");
  s = ValidSpec();
  s.panels[0].bands.push_back({0.5, 0.5, kRed, "b"});
  ExpectInvalid(s, "panels[0].bands[0].x1");
  s = ValidSpec();
  s.panels[0].bands.push_back({NAN, 0.5, kRed, "b"});
  ExpectInvalid(s, "panels[0].bands[0].x0");
  s = ValidSpec();
  s.panels[0].x_range = AxisRange{1.0, 1.0};
  ExpectInvalid(s, "panels[0].x_range.hi");
  s.panels[0].x_range = AxisRange{1e6, 1e6 + 1e-6};  // below double-precision drawing
  ExpectInvalid(s, "panels[0].x_range.hi");
  s.panels[0].x_range = AxisRange{-1e308, 1e308};
  ExpectInvalid(s, "panels[0].x_range");
}

TEST_F(RenderTest, DashedNoisyAndDegenerateDataRender) {
  // Dashes across thousands of short, noisy segments (phase rounding at dash ends) and a
  // series whose values differ only in the last bits.
  Series noisy = Line({}, {}, kRed, 1.3f);
  noisy.dashed = true;
  Series flat = Line({}, {}, kBlue, 1.0f);
  unsigned state = 1;
  for (int i = 0; i < 20000; ++i) {
    state = state * 1103515245u + 12345u;
    noisy.x.push_back(i * 1e-4);
    noisy.y.push_back(0.5 + 0.3 * std::sin(i * 1e-3) + ((state >> 16) % 1000) * 1e-4);
    flat.x.push_back(i * 1e-4);
    flat.y.push_back(1.0 + (i % 2) * 2.220446049250313e-16);
  }
  PlotSpec spec = UnitPanel({noisy});
  spec.panels[0].x_range.reset();
  spec.panels[0].y_range.reset();
  Panel second;
  second.series = {flat};
  spec.panels.push_back(second);
  const Image img = Render(spec);
  EXPECT_EQ(img.width, spec.width);
  const FigureLayout l = Layout(spec);
  EXPECT_GT(Count(img, l.panels[0].plot, IsRed), 500);
  EXPECT_GT(l.panels[1].y.hi - l.panels[1].y.lo, 0.1);  // widened, ticks drawable
  EXPECT_GE(l.panels[1].y_ticks.size(), 2u);
}

TEST_F(RenderTest, RenderRejectsBadSpecWithTheField) {
  PlotSpec s = ValidSpec();
  s.width = 5000;
  auto png = renderer_->RenderPng(s);
  ASSERT_FALSE(png.ok());
  EXPECT_EQ(png.status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(png.status().field(), "width");
}

// ---- ticks ---------------------------------------------------------------------------------

TEST(TicksTest, NiceTicksUnitInterval) {
  EXPECT_EQ(NiceTicks(0.0, 1.0, 5), (std::vector<double>{0.0, 0.2, 0.4, 0.6, 0.8, 1.0}));
  EXPECT_EQ(NiceTicks(0.0, 10.0, 5), (std::vector<double>{0, 2, 4, 6, 8, 10}));
  EXPECT_EQ(NiceTicks(0.0, 0.3, 3), (std::vector<double>{0.0, 0.1, 0.2, 0.3}));
  EXPECT_DOUBLE_EQ(NiceStep(0.0, 1.0, 5), 0.2);
}

TEST(TicksTest, NiceTicksAreRoundMultiplesInsideTheRange) {
  const struct {
    double lo, hi;
    int n;
  } cases[] = {{-3.7, 12.1, 6}, {0.0, 1e9, 5}, {1.0, 1.0001, 5}, {-250.0, -3.0, 8},
               {-1.1, 1.1, 3},  {2e6, 3e6, 9}, {1e-9, 3e-9, 4},  {0.0, 9.996, 10}};
  for (const auto& c : cases) {
    const std::vector<double> t = NiceTicks(c.lo, c.hi, c.n);
    ASSERT_GE(t.size(), 2u) << c.lo << " " << c.hi;
    EXPECT_LE(static_cast<int>(t.size()), 2 * c.n + 1) << c.lo << " " << c.hi;
    const double step = NiceStep(c.lo, c.hi, c.n);
    const double mant = step / std::pow(10.0, std::floor(std::log10(step) + 1e-9));
    EXPECT_TRUE(std::fabs(mant - 1) < 1e-9 || std::fabs(mant - 2) < 1e-9 ||
                std::fabs(mant - 5) < 1e-9)
        << step;
    for (size_t i = 0; i < t.size(); ++i) {
      EXPECT_GE(t[i], c.lo - 1e-9 * step);
      EXPECT_LE(t[i], c.hi + 1e-9 * step);
      EXPECT_NEAR(std::remainder(t[i], step), 0.0, 1e-9 * step);
      if (i > 0) {
        EXPECT_NEAR(t[i] - t[i - 1], step, 1e-9 * step);
      }
    }
  }
}

TEST(TicksTest, NiceTicksDegenerateInput) {
  EXPECT_TRUE(NiceTicks(1.0, 1.0, 5).empty());
  EXPECT_TRUE(NiceTicks(2.0, 1.0, 5).empty());
  EXPECT_TRUE(NiceTicks(NAN, 1.0, 5).empty());
  EXPECT_TRUE(NiceTicks(0.0, INFINITY, 5).empty());
  EXPECT_EQ(NiceStep(1.0, 1.0, 5), 0.0);
  // Far beyond 2^53 steps from zero: still terminates, ascending, inside the range.
  const std::vector<double> far = NiceTicks(1e17, 1e17 + 640.0, 5);
  ASSERT_FALSE(far.empty());
  for (size_t i = 0; i < far.size(); ++i) {
    EXPECT_GE(far[i], 1e17);
    EXPECT_LE(far[i], 1e17 + 640.0);
    if (i > 0) {
      EXPECT_GT(far[i], far[i - 1]);
    }
  }
}

TEST(TicksTest, FormatTick) {
  EXPECT_EQ(FormatTick(0.1 + 0.2, 0.1), "0.3");
  EXPECT_EQ(FormatTick(-3.0, 1.0), "-3");
  EXPECT_EQ(FormatTick(25.0, 5.0), "25");
  EXPECT_EQ(FormatTick(0.25, 0.05), "0.25");
  EXPECT_EQ(FormatTick(1e-17, 0.2), "0");
  EXPECT_EQ(FormatTick(-0.0, 0.2), "0");
  EXPECT_EQ(FormatTick(2.5e-6, 5e-7), "2.5e-6");
  EXPECT_EQ(FormatTick(1.2e7, 2e6), "1.2e7");
  EXPECT_EQ(FormatTick(2e6, 2e5), "2e6");
}

TEST(TicksTest, LogTicksAtDecades) {
  EXPECT_EQ(LogTicks(1e-3, 1e2, 8), (std::vector<double>{1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0}));
  EXPECT_EQ(LogTicks(0.5, 2000.0, 8), (std::vector<double>{1.0, 10.0, 100.0, 1000.0}));
  // 13 decades for at most 4 ticks: every 4th decade, exponents multiples of 4.
  EXPECT_EQ(LogTicks(1e-6, 1e6, 4), (std::vector<double>{1e-4, 1.0, 1e4}));
  // Less than two decades: 1, 2, 5 x 10^k; less than that: linear nice ticks.
  EXPECT_EQ(LogTicks(2.0, 30.0, 5), (std::vector<double>{2.0, 5.0, 10.0, 20.0}));
  const std::vector<double> narrow = LogTicks(3.0, 5.0, 5);
  ASSERT_GE(narrow.size(), 2u);
  for (double v : narrow) {
    EXPECT_GE(v, 3.0);
    EXPECT_LE(v, 5.0);
  }
  EXPECT_TRUE(LogTicks(0.0, 10.0, 5).empty());
  EXPECT_TRUE(LogTicks(-1.0, 10.0, 5).empty());
}

TEST(TicksTest, FormatLogTick) {
  EXPECT_EQ(FormatLogTick(1e-3), "10\u207b\u00b3");
  EXPECT_EQ(FormatLogTick(1.0), "10\u2070");
  EXPECT_EQ(FormatLogTick(1e12), "10\u00b9\u00b2");
  EXPECT_EQ(FormatLogTick(20.0), "20");
  EXPECT_EQ(FormatLogTick(0.05), "0.05");
  EXPECT_EQ(FormatLogTick(2.5e-7), "2.5e-7");
}

// ---- PNG -----------------------------------------------------------------------------------

TEST(PngTest, RoundTripOpaqueAndTranslucent) {
  for (uint8_t alpha : {uint8_t{255}, uint8_t{100}}) {
    Image img;
    img.width = 37;
    img.height = 11;
    for (int y = 0; y < img.height; ++y) {
      for (int x = 0; x < img.width; ++x) {
        img.rgba.push_back(static_cast<uint8_t>(x * 7));
        img.rgba.push_back(static_cast<uint8_t>(y * 20));
        img.rgba.push_back(static_cast<uint8_t>(x ^ y));
        img.rgba.push_back(x == 3 ? alpha : 255);
      }
    }
    auto png = EncodePng(img);
    ASSERT_TRUE(png.ok()) << png.status().ToString();
    auto back = DecodePng(*png);
    ASSERT_TRUE(back.ok()) << back.status().ToString();
    EXPECT_EQ(back->width, img.width);
    EXPECT_EQ(back->height, img.height);
    EXPECT_EQ(back->rgba, img.rgba);
  }
}

TEST(PngTest, RejectsGarbageAndBadImages) {
  EXPECT_FALSE(DecodePng({}).ok());
  EXPECT_FALSE(DecodePng({1, 2, 3, 4, 5, 6, 7, 8, 9, 10}).ok());
  Image img;
  img.width = 4;
  img.height = 4;
  img.rgba.resize(4 * 4 * 4, 255);
  auto png = EncodePng(img);
  ASSERT_TRUE(png.ok());
  std::vector<uint8_t> cut(png->begin(), png->begin() + static_cast<long>(png->size() / 2));
  EXPECT_FALSE(DecodePng(cut).ok());
  img.rgba.pop_back();
  EXPECT_FALSE(EncodePng(img).ok());
}

// ---- rendering -----------------------------------------------------------------------------

TEST_F(RenderTest, SizeOfThePng) {
  const Image img = Render(Labelled());
  EXPECT_EQ(img.width, 600);
  EXPECT_EQ(img.height, 400);
  PlotSpec wide = Labelled();
  wide.width = 1200;
  wide.height = 300;
  const Image img2 = Render(wide);
  EXPECT_EQ(img2.width, 1200);
  EXPECT_EQ(img2.height, 300);
  EXPECT_EQ(img2.At(0, 0).r, 255);  // white background, opaque
  EXPECT_EQ(img2.At(0, 0).a, 255);
}

TEST_F(RenderTest, HorizontalLineIsWhereTheDataSays) {
  const PlotSpec spec = UnitPanel({Line({0.0, 1.0}, {0.5, 0.5}, kRed)});
  const FigureLayout layout = Layout(spec);
  const Image img = Render(spec);
  ASSERT_EQ(layout.panels.size(), 1u);
  const PanelLayout& p = layout.panels[0];
  const int row = static_cast<int>(std::floor(p.YToPixel(0.5)));
  EXPECT_NEAR(row, p.plot.y + p.plot.h / 2, 1);
  for (int x = p.plot.x + 3; x < p.plot.x + p.plot.w - 3; x += 5) {
    EXPECT_TRUE(IsRed(img.At(x, row))) << "x=" << x << " row=" << row;
  }
  // Nothing red in the axes box more than 2 px away from the line.
  int far_red = 0;
  for (int y = p.plot.y; y < p.plot.y + p.plot.h; ++y) {
    if (std::abs(y - row) <= 2) continue;
    far_red += Count(img, PixelRect{p.plot.x, y, p.plot.w, 1}, IsRed);
  }
  EXPECT_EQ(far_red, 0);
}

TEST_F(RenderTest, DiagonalPassesThroughTheCentre) {
  const PlotSpec spec = UnitPanel({Line({0.0, 1.0}, {0.0, 1.0}, kRed)});
  const PanelLayout p = Layout(spec).panels.at(0);
  const Image img = Render(spec);
  for (double t : {0.25, 0.5, 0.75}) {
    const int x = static_cast<int>(std::floor(p.XToPixel(t)));
    const int y = static_cast<int>(std::floor(p.YToPixel(t)));
    int red = Count(img, PixelRect{x - 1, y - 1, 3, 3}, IsRed);
    EXPECT_GT(red, 0) << t;
    EXPECT_FALSE(IsRed(img.At(x, y + 30)));
  }
}

TEST_F(RenderTest, NanAndInfBreakTheLine) {
  Series s = Line({}, {}, kRed);
  for (int i = 0; i <= 100; ++i) {
    const double x = i / 100.0;
    s.x.push_back(x);
    s.y.push_back((x > 0.42 && x < 0.58) ? (i % 2 ? NAN : INFINITY) : 0.5);
  }
  const PlotSpec spec = UnitPanel({s});
  const PanelLayout p = Layout(spec).panels.at(0);
  const Image img = Render(spec);
  const int row = static_cast<int>(std::floor(p.YToPixel(0.5)));
  EXPECT_TRUE(IsRed(img.At(static_cast<int>(p.XToPixel(0.2)), row)));
  EXPECT_TRUE(IsRed(img.At(static_cast<int>(p.XToPixel(0.8)), row)));
  EXPECT_EQ(Count(img,
                  PixelRect{static_cast<int>(p.XToPixel(0.46)), row - 3,
                            static_cast<int>(p.XToPixel(0.54) - p.XToPixel(0.46)), 7},
                  IsRed),
            0);
}

TEST_F(RenderTest, DashedLineHasGaps) {
  Series s = Line({0.0, 1.0}, {0.5, 0.5}, kRed);
  s.dashed = true;
  const PlotSpec spec = UnitPanel({s});
  const PanelLayout p = Layout(spec).panels.at(0);
  const Image img = Render(spec);
  const int row = static_cast<int>(std::floor(p.YToPixel(0.5)));
  const PixelRect line{p.plot.x + 2, row, p.plot.w - 4, 1};
  const int red = Count(img, line, IsRed);
  const int gaps = Count(img, line, [](Color c) { return c.r > 200 && c.g > 200 && c.b > 200; });
  EXPECT_GT(red, line.w / 4);
  EXPECT_GT(gaps, line.w / 5);
}

TEST_F(RenderTest, TextIsDrawnInTitleAndLabelBoxes) {
  const PlotSpec spec = Labelled();
  const FigureLayout layout = Layout(spec);
  const Image img = Render(spec);
  ASSERT_GT(Area(layout.title), 0);
  const PanelLayout& p = layout.panels.at(0);
  for (const PixelRect& r : {layout.title, p.title, p.x_label, p.y_label, p.legend}) {
    ASSERT_GT(Area(r), 0);
    EXPECT_GT(Count(img, r, IsDark), 15) << r.x << "," << r.y << " " << r.w << "x" << r.h;
  }
  // The y label is rotated: its box is taller than wide.
  EXPECT_GT(p.y_label.h, p.y_label.w);
  // The legend shows the series colour.
  EXPECT_GT(Count(img, p.legend, [](Color c) { return c.b > 200 && c.r < 60 && c.g < 60; }), 10);
  // Tick labels below the axes box.
  EXPECT_GT(
      Count(img, PixelRect{p.plot.x - 10, p.plot.y + p.plot.h + 3, p.plot.w + 20, 16}, IsDark), 30);
}

TEST_F(RenderTest, BlankTitleLeavesItsBoxWhite) {
  PlotSpec titled = Labelled();
  PlotSpec blank = Labelled();
  blank.title = "    ";
  const FigureLayout lt = Layout(titled);
  const FigureLayout lb = Layout(blank);
  ASSERT_GT(Area(lb.title), 0);
  const PixelRect region{0, lt.title.y, titled.width, lt.title.h};
  EXPECT_GT(Count(Render(titled), region, IsDark), 30);
  EXPECT_EQ(Count(Render(blank), region, [](Color c) { return !IsWhite(c); }), 0);
  // No title at all: no title box, and the panel moves up.
  PlotSpec none = Labelled();
  none.title.clear();
  const FigureLayout ln = Layout(none);
  EXPECT_EQ(Area(ln.title), 0);
  EXPECT_LT(ln.panels[0].plot.y, lt.panels[0].plot.y);
  EXPECT_EQ(Count(Render(none), PixelRect{0, 0, none.width, ln.panels[0].title.y},
                  [](Color c) { return !IsWhite(c); }),
            0);
}

TEST_F(RenderTest, LogAxisMapsDecadesEvenly) {
  Series s = Line({}, {}, kRed);
  for (int i = 0; i <= 300; ++i) {
    s.x.push_back(i / 100.0);
    s.y.push_back(std::pow(10.0, i / 100.0));  // 1 .. 1000: a straight line on a log axis
  }
  PlotSpec spec;
  spec.width = 700;
  spec.height = 500;
  Panel panel;
  panel.log_y = true;
  panel.y_label = "objective [1]";
  panel.series = {s};
  spec.panels = {panel};
  const PanelLayout p = Layout(spec).panels.at(0);
  EXPECT_EQ(p.y_ticks, (std::vector<double>{1.0, 10.0, 100.0, 1000.0}));
  EXPECT_GT(p.y.lo, 0.5);
  EXPECT_LT(p.y.lo, 1.0);
  // Decades are equally spaced.
  const double d1 = p.YToPixel(1.0) - p.YToPixel(10.0);
  const double d2 = p.YToPixel(10.0) - p.YToPixel(100.0);
  EXPECT_NEAR(d1, d2, 1e-9);
  EXPECT_GT(d1, 50.0);
  const Image img = Render(spec);
  const int x = static_cast<int>(std::floor(p.XToPixel(1.5)));
  const int y = static_cast<int>(std::floor(p.YToPixel(std::pow(10.0, 1.5))));
  EXPECT_NEAR(y, (p.YToPixel(1.0) + p.YToPixel(1000.0)) / 2.0, 2.0);
  EXPECT_GT(Count(img, PixelRect{x - 1, y - 1, 3, 3}, IsRed), 0);
  // Where a linear axis would put 10^1.5 (near the bottom) there is no line.
  const double lin = p.plot.y + p.plot.h * (1.0 - (31.6 - p.y.lo) / (p.y.hi - p.y.lo));
  EXPECT_EQ(Count(img, PixelRect{x - 2, static_cast<int>(lin) - 2, 5, 5}, IsRed), 0);
  // Tick labels ("10⁰" ...) are drawn left of the axes box.
  EXPECT_GT(Count(img, PixelRect{0, p.plot.y, p.plot.x - 6, p.plot.h}, IsDark), 60);
}

TEST_F(RenderTest, BandIsShadedAndInTheLegend) {
  PlotSpec spec = UnitPanel({Line({0.0, 1.0}, {0.9, 0.9}, kRed)});
  spec.panels[0].bands.push_back({0.3, 0.6, Color{0, 160, 0, 255}, "controller on"});
  const PanelLayout p = Layout(spec).panels.at(0);
  const Image img = Render(spec);
  // Between grid lines (0.37 is not a multiple of a nice step here).
  const int y = static_cast<int>(p.YToPixel(0.37));
  const Color inside = img.At(static_cast<int>(p.XToPixel(0.45)), y);
  const Color outside = img.At(static_cast<int>(p.XToPixel(0.15)), y);
  EXPECT_GT(inside.g, inside.r + 20);  // green, but translucent (not the full colour)
  EXPECT_GT(inside.r, 100);
  EXPECT_TRUE(IsWhite(outside));
  ASSERT_GT(Area(p.legend), 0);
  EXPECT_GT(Count(img, p.legend, [](Color c) { return c.g > c.r + 20 && c.g > c.b + 20; }), 20);
}

TEST_F(RenderTest, StackedPanelsShareTheXExtent) {
  PlotSpec spec = Labelled();
  spec.height = 600;
  spec.panels.push_back(spec.panels[0]);
  spec.panels[1].y_label = "error [deg]";
  spec.panels[1].log_y = true;
  spec.panels[1].y_range.reset();
  const FigureLayout l = Layout(spec);
  ASSERT_EQ(l.panels.size(), 2u);
  EXPECT_EQ(l.panels[0].plot.x, l.panels[1].plot.x);
  EXPECT_EQ(l.panels[0].plot.w, l.panels[1].plot.w);
  EXPECT_GT(l.panels[1].plot.y, l.panels[0].plot.y + l.panels[0].plot.h);
  EXPECT_LE(l.panels[1].plot.y + l.panels[1].plot.h, spec.height);
}

TEST_F(RenderTest, SameSpecGivesIdenticalBytes) {
  PlotSpec spec = Labelled();
  Series many = Line({}, {}, Color{200, 30, 30, 255}, 1.5f);
  for (int i = 0; i < 3000; ++i) {
    many.x.push_back(i * 1e-3);
    many.y.push_back(0.5 + 0.4 * std::sin(i * 0.01));
  }
  spec.panels[0].series.push_back(many);
  spec.panels[0].bands.push_back({0.5, 2.0, Color{0, 160, 0, 60}, "on"});
  spec.panels[0].x_range.reset();
  const std::vector<uint8_t> a = Png(spec);
  PlotSpec other = UnitPanel({Line({0, 1}, {0, 1}, kRed)}, 300, 200);  // forces a resize
  Png(other);
  const std::vector<uint8_t> b = Png(spec);
  ASSERT_FALSE(a.empty());
  EXPECT_EQ(a, b);
}

TEST_F(RenderTest, ManyPointsAndOutOfRangeValues) {
  Series s = Line({}, {}, kRed, 1.0f);
  for (int i = 0; i < 200000; ++i) {
    s.x.push_back(i * 1e-5);
    s.y.push_back(((i * 7919) % 1000) / 1000.0);
  }
  s.y[5] = 1e300;
  s.y[6] = -1e300;
  PlotSpec spec = UnitPanel({s}, 800, 300);
  spec.panels[0].x_range = AxisRange{0.5, 1.5};
  const Image img = Render(spec);
  EXPECT_EQ(img.width, 800);
  EXPECT_GT(Count(img, Layout(spec).panels.at(0).plot, IsRed), 1000);
}

}  // namespace
}  // namespace jointlab::render
