// render_plot: one 1200x600 PNG of a tracking plot (reference and arm angle over 2.5 s, 2 500
// points each, in deg; a shaded "controller on" band) with a live Renderer.
#include <benchmark/benchmark.h>

#include <cmath>
#include <memory>
#include <vector>

#include "jointlab/render/renderer.h"

namespace {

using jointlab::render::Band;
using jointlab::render::Color;
using jointlab::render::Panel;
using jointlab::render::PlotSpec;
using jointlab::render::Renderer;
using jointlab::render::Series;

PlotSpec TrackingPlot() {
  constexpr int kPoints = 2500;
  constexpr double kDt = 1e-3;  // s
  constexpr double kPi = 3.14159265358979323846;
  Series ref, arm;
  ref.label = "reference q_ref";
  ref.color = Color{31, 119, 180, 255};
  ref.dashed = true;
  arm.label = "arm angle q_A";
  arm.color = Color{214, 39, 40, 255};
  for (int k = 0; k < kPoints; ++k) {
    const double t = k * kDt;
    ref.x.push_back(t);
    ref.y.push_back(30.0 * std::sin(2.0 * kPi * 2.0 * t));
    arm.x.push_back(t);
    arm.y.push_back(30.0 * std::sin(2.0 * kPi * 2.0 * (t - 0.01)) *
                        (1.0 - 0.3 * std::exp(-4.0 * t)) +
                    0.4 * std::sin(2.0 * kPi * 37.0 * t));
  }
  Panel p;
  p.title = "Reference and arm angle";
  p.x_label = "time [s]";
  p.y_label = "angle [deg]";
  p.series = {ref, arm};
  p.bands = {Band{0.5, 2.0, Color{44, 160, 44, 255}, "controller on"}};
  PlotSpec spec;
  spec.width = 1200;
  spec.height = 600;
  spec.title = "Joint tracking";
  spec.panels = {p};
  return spec;
}

void BM_render_plot(benchmark::State& state) {
  auto renderer = Renderer::Create();
  if (!renderer.ok()) {
    state.SkipWithError(renderer.status().ToString().c_str());
    return;
  }
  const PlotSpec spec = TrackingPlot();
  size_t bytes = 0;
  for (auto _ : state) {
    auto png = (*renderer)->RenderPng(spec);
    if (!png.ok()) {
      state.SkipWithError(png.status().ToString().c_str());
      return;
    }
    bytes = png->size();
    benchmark::DoNotOptimize(png->data());
  }
  state.counters["png_bytes"] = static_cast<double>(bytes);
}

}  // namespace

BENCHMARK(BM_render_plot)->Name("render_plot")->Unit(benchmark::kMillisecond);
