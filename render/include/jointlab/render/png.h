// 8-bit RGBA images and their PNG encoding. Used by the renderer; the decoder is there for tests
// and tools, so they need no image library of their own.
#pragma once

#include <cstdint>
#include <vector>

#include "jointlab/render/plot.h"
#include "jointlab/status.h"

namespace jointlab::render {

/// Row-major RGBA pixels, top row first, 4 bytes per pixel (r, g, b, a).
struct Image {
  int width = 0;
  int height = 0;
  std::vector<uint8_t> rgba;  ///< width * height * 4 bytes

  /// Pixel (x, y), x to the right, y down from the top-left corner; must be inside.
  Color At(int x, int y) const {
    const size_t i =
        (static_cast<size_t>(y) * static_cast<size_t>(width) + static_cast<size_t>(x)) * 4;
    return Color{rgba[i], rgba[i + 1], rgba[i + 2], rgba[i + 3]};
  }
};

/// PNG bytes of `image`: 8-bit RGB when every pixel is opaque, else RGBA; zlib level
/// `compression_level` (0..9) and fixed filters, no time chunk, so equal images give equal bytes.
Result<std::vector<uint8_t>> EncodePng(const Image& image, int compression_level = 3);

/// Decodes any PNG (palette, grey, 16-bit, interlaced) to 8-bit RGBA.
Result<Image> DecodePng(const std::vector<uint8_t>& png);

}  // namespace jointlab::render
