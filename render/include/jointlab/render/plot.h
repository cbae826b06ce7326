// Plot description: what a figure shows. Plain data, no drawing code; Validate() checks it.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "jointlab/status.h"

namespace jointlab::render {

/// An sRGB colour, 8 bits per channel; a = 255 is opaque.
struct Color {
  uint8_t r = 0, g = 0, b = 0, a = 255;
};

/// A polyline in data coordinates. x and y have the same length; a NaN or infinite point (or,
/// on a log axis, y <= 0) breaks the line there. Points need not be sorted.
struct Series {
  std::vector<double> x, y;  ///< data units of the panel's axes, one value per point
  Color color;               ///< line colour (alpha honoured)
  float width_px = 1.5f;     ///< line width in output pixels, (0, 20]
  std::string label;         ///< legend text (UTF-8); empty = not in the legend
  bool dashed = false;       ///< dashed instead of solid
};

/// A shaded x-interval [x0, x1] over the full panel height (e.g. "controller on").
struct Band {
  double x0 = 0.0, x1 = 0.0;  ///< data units of the x axis, x0 < x1
  Color color;                ///< fill; an opaque colour (a = 255) is drawn at alpha 64
  std::string label;          ///< legend text (UTF-8); empty = not in the legend
};

/// A closed data interval [lo, hi] for an axis, lo < hi (and lo > 0 on a log axis).
struct AxisRange {
  double lo = 0.0, hi = 1.0;
};

/// One set of axes. Ranges not fixed are fitted to the data (x tight, y with 5 % margins).
struct Panel {
  std::string title;    ///< shown above the axes; empty = no title line
  std::string x_label;  ///< with units, e.g. "time [s]"; empty = none
  std::string y_label;  ///< with units, e.g. "error [deg]"; drawn rotated along the y axis
  bool log_y = false;   ///< decades on y; needs positive y values
  std::vector<Series> series;
  std::vector<Band> bands;
  std::optional<AxisRange> x_range;  ///< fixed x range, data units
  std::optional<AxisRange> y_range;  ///< fixed y range, data units (not log10)
};

/// A figure: panels stacked top to bottom, sharing the figure width.
struct PlotSpec {
  int width = 1200;           ///< output pixels, 64..4096
  int height = 600;           ///< output pixels, 64..4096
  std::string title;          ///< figure title on top; empty = none
  std::vector<Panel> panels;  ///< 1..16 panels

  /// Ok, or InvalidArgument naming the field at fault, e.g.
  /// "panels[1].series[0].y: must have as many values as x".
  Status Validate() const;
};

}  // namespace jointlab::render
