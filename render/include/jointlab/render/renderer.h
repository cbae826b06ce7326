// Renderer: PlotSpec in, PNG bytes out, drawn offscreen with OpenGL (OSMesa, llvmpipe) and
// FreeType text. No GL, FreeType or libpng type appears here.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "jointlab/render/plot.h"
#include "jointlab/status.h"

namespace jointlab::render {

/// Where to find the fonts (package fonts-dejavu-core by default).
struct RendererOptions {
  std::string font_path = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";
  /// Titles; when the file is missing the regular face is used for them.
  std::string bold_font_path = "/usr/share/fonts/truetype/dejavu/DejaVuSans-Bold.ttf";
  /// zlib level of the PNGs, 0..9; fixed so that equal specs give equal bytes.
  int png_compression_level = 3;
};

/// A pixel rectangle: top-left corner (x right, y down from the image's top-left), size in px.
/// w = h = 0 means "absent".
struct PixelRect {
  int x = 0, y = 0, w = 0, h = 0;
};

/// Where one panel went, in output pixels, and the axis ranges and ticks it shows.
struct PanelLayout {
  PixelRect plot;     ///< the axes box, its 1-px black frame included
  PixelRect title;    ///< panel title text box
  PixelRect x_label;  ///< x axis label text box
  PixelRect y_label;  ///< y axis label text box (rotated text, so tall and narrow)
  PixelRect legend;   ///< legend box, right of the axes
  AxisRange x, y;     ///< data ranges shown (y in data units also when log_y)
  bool log_y = false;
  std::vector<double> x_ticks, y_ticks;  ///< data values of the labelled ticks

  /// Horizontal pixel coordinate (continuous, 0 = left edge of the image) of data x.
  double XToPixel(double x_data) const;
  /// Vertical pixel coordinate (continuous, 0 = top edge of the image) of data y.
  double YToPixel(double y_data) const;
};

/// Where everything of a figure went.
struct FigureLayout {
  int width = 0, height = 0;  ///< output pixels
  PixelRect title;            ///< figure title text box
  std::vector<PanelLayout> panels;
};

/// Draws PlotSpecs to PNG. Owns one OSMesa context (and its offscreen buffers, re-sized when the
/// figure size changes) and the FreeType faces, kept for the object's life: create one per
/// process and keep it. Not thread-safe: use a Renderer from one thread only (a process needing
/// plots from several threads hands them to one rendering thread). Create() sets LP_NUM_THREADS
/// to 2 unless it is set already (llvmpipe's rasteriser threads), before making the context.
class Renderer {
 public:
  /// Loads the fonts and creates the GL context; Internal when OSMesa or FreeType fail.
  static Result<std::unique_ptr<Renderer>> Create(const RendererOptions& options = {});
  ~Renderer();
  Renderer(const Renderer&) = delete;
  Renderer& operator=(const Renderer&) = delete;

  /// PNG (8-bit RGB, spec.width x spec.height) of the figure; InvalidArgument for a bad spec
  /// (see PlotSpec::Validate). The same spec gives the same bytes.
  Result<std::vector<uint8_t>> RenderPng(const PlotSpec& spec);

  /// The pixel layout RenderPng uses for `spec` (for tests and image maps).
  Result<FigureLayout> ComputeLayout(const PlotSpec& spec);

 private:
  struct Impl;
  explicit Renderer(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace jointlab::render
