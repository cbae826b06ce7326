// Internal: FreeType text measuring and rasterising to coverage bitmaps (UTF-8 in).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "jointlab/status.h"

namespace jointlab::render::internal {

enum class FontStyle { kRegular, kBold };

/// 8-bit coverage, row-major, top row first. The pen starts at (origin_x, baseline).
struct TextBitmap {
  int w = 0, h = 0;
  int origin_x = 0;
  int baseline = 0;
  std::vector<uint8_t> coverage;
};

/// Measures and rasterises single-line text. Glyphs are cached per (style, size, code point).
class TextRasterizer {
 public:
  /// Loads `regular_path`; `bold_path` may be missing (the regular face is used instead).
  static Result<std::unique_ptr<TextRasterizer>> Create(const std::string& regular_path,
                                                        const std::string& bold_path);
  ~TextRasterizer();
  TextRasterizer(const TextRasterizer&) = delete;
  TextRasterizer& operator=(const TextRasterizer&) = delete;

  /// Advance width of the text, pixels.
  int Width(const std::string& utf8, int px, FontStyle style);
  /// Line box height (ascender - descender), pixels.
  int LineHeight(int px, FontStyle style);
  /// Ascender (baseline below the line box top), pixels.
  int Ascent(int px, FontStyle style);
  /// The text, or its longest prefix followed by "…" that fits into max_width pixels.
  std::string Fit(const std::string& utf8, int px, FontStyle style, int max_width);
  /// Coverage of the text: w = Width + 2 (1 px margin each side), h = LineHeight.
  TextBitmap Rasterize(const std::string& utf8, int px, FontStyle style);

 private:
  struct Impl;
  explicit TextRasterizer(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

/// Code points of UTF-8 text; malformed bytes become U+FFFD.
std::vector<uint32_t> DecodeUtf8(const std::string& s);

}  // namespace jointlab::render::internal
