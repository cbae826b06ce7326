// FreeType text: faces loaded once, glyph coverage cached, light hinting, kerning.
#include "text.h"

#include <ft2build.h>
#include FT_FREETYPE_H

#include <algorithm>
#include <cstring>
#include <unordered_map>

namespace jointlab::render::internal {
namespace {

struct Glyph {
  FT_UInt index = 0;
  int advance = 0;  // pixels
  int left = 0;     // bitmap left edge relative to the pen
  int top = 0;      // bitmap top edge above the baseline
  int w = 0, h = 0;
  std::vector<uint8_t> bitmap;  // w * h coverage
};

struct Face {
  FT_Face face = nullptr;
  int size_px = 0;
};

uint64_t GlyphKey(FontStyle style, int px, uint32_t cp) {
  return (static_cast<uint64_t>(style == FontStyle::kBold) << 48) |
         (static_cast<uint64_t>(static_cast<uint32_t>(px)) << 32) | cp;
}

}  // namespace

std::vector<uint32_t> DecodeUtf8(const std::string& s) {
  std::vector<uint32_t> out;
  out.reserve(s.size());
  const auto* p = reinterpret_cast<const unsigned char*>(s.data());
  const size_t n = s.size();
  size_t i = 0;
  while (i < n) {
    const unsigned char c = p[i];
    int extra = 0;
    uint32_t cp = 0;
    if (c < 0x80) {
      cp = c;
    } else if ((c & 0xE0) == 0xC0) {
      cp = c & 0x1Fu;
      extra = 1;
    } else if ((c & 0xF0) == 0xE0) {
      cp = c & 0x0Fu;
      extra = 2;
    } else if ((c & 0xF8) == 0xF0) {
      cp = c & 0x07u;
      extra = 3;
    } else {
      out.push_back(0xFFFD);
      ++i;
      continue;
    }
    bool ok = true;
    for (int k = 1; k <= extra; ++k) {
      if (i + static_cast<size_t>(k) >= n || (p[i + static_cast<size_t>(k)] & 0xC0) != 0x80) {
        ok = false;
        break;
      }
      cp = (cp << 6) | (p[i + static_cast<size_t>(k)] & 0x3Fu);
    }
    if (!ok) {
      out.push_back(0xFFFD);
      ++i;
      continue;
    }
    out.push_back(cp > 0x10FFFF ? 0xFFFDu : cp);
    i += static_cast<size_t>(extra) + 1;
  }
  return out;
}

struct TextRasterizer::Impl {
  FT_Library library = nullptr;
  Face regular;
  Face bold;  // face == nullptr: use regular
  std::unordered_map<uint64_t, Glyph> cache;

  ~Impl() {
    if (bold.face != nullptr) FT_Done_Face(bold.face);
    if (regular.face != nullptr) FT_Done_Face(regular.face);
    if (library != nullptr) FT_Done_FreeType(library);
  }

  Face& FaceFor(FontStyle style) {
    return (style == FontStyle::kBold && bold.face != nullptr) ? bold : regular;
  }

  FT_Face Sized(FontStyle style, int px) {
    Face& f = FaceFor(style);
    if (f.size_px != px) {
      FT_Set_Pixel_Sizes(f.face, 0, static_cast<FT_UInt>(px));
      f.size_px = px;
    }
    return f.face;
  }

  const Glyph& Get(FontStyle style, int px, uint32_t cp) {
    const uint64_t key = GlyphKey(style, px, cp);
    auto it = cache.find(key);
    if (it != cache.end()) return it->second;
    Glyph g;
    FT_Face face = Sized(style, px);
    g.index = FT_Get_Char_Index(face, cp);
    if (FT_Load_Glyph(face, g.index, FT_LOAD_TARGET_LIGHT) == 0 &&
        FT_Render_Glyph(face->glyph, FT_RENDER_MODE_NORMAL) == 0) {
      const FT_GlyphSlot slot = face->glyph;
      g.advance = static_cast<int>((slot->advance.x + 32) >> 6);
      g.left = slot->bitmap_left;
      g.top = slot->bitmap_top;
      const FT_Bitmap& bm = slot->bitmap;
      g.w = static_cast<int>(bm.width);
      g.h = static_cast<int>(bm.rows);
      if (bm.pixel_mode == FT_PIXEL_MODE_GRAY && g.w > 0 && g.h > 0) {
        g.bitmap.resize(static_cast<size_t>(g.w) * static_cast<size_t>(g.h));
        for (int y = 0; y < g.h; ++y) {
          std::memcpy(g.bitmap.data() + static_cast<size_t>(y) * static_cast<size_t>(g.w),
                      bm.buffer + static_cast<ptrdiff_t>(y) * bm.pitch, static_cast<size_t>(g.w));
        }
      } else {
        g.w = g.h = 0;
      }
    }
    return cache.emplace(key, std::move(g)).first->second;
  }

  int Kerning(FontStyle style, int px, FT_UInt prev, FT_UInt next) {
    FT_Face face = Sized(style, px);
    if (prev == 0 || next == 0 || !FT_HAS_KERNING(face)) return 0;
    FT_Vector delta{0, 0};
    if (FT_Get_Kerning(face, prev, next, FT_KERNING_DEFAULT, &delta) != 0) return 0;
    return static_cast<int>((delta.x + 32) >> 6);
  }

  // Calls fn(glyph, pen_x) for each code point; returns the final pen position.
  template <typename Fn>
  int Layout(const std::vector<uint32_t>& cps, int px, FontStyle style, Fn&& fn) {
    int pen = 0;
    FT_UInt prev = 0;
    for (uint32_t cp : cps) {
      const Glyph& g = Get(style, px, cp);
      pen += Kerning(style, px, prev, g.index);
      fn(g, pen);
      pen += g.advance;
      prev = g.index;
    }
    return pen;
  }
};

TextRasterizer::TextRasterizer(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
TextRasterizer::~TextRasterizer() = default;

Result<std::unique_ptr<TextRasterizer>> TextRasterizer::Create(const std::string& regular_path,
                                                               const std::string& bold_path) {
  auto impl = std::make_unique<Impl>();
  if (FT_Init_FreeType(&impl->library) != 0) {
    return Status(StatusCode::kInternal, "FreeType initialisation failed");
  }
  if (FT_New_Face(impl->library, regular_path.c_str(), 0, &impl->regular.face) != 0) {
    impl->regular.face = nullptr;
    return Status(StatusCode::kInternal,
                  "cannot load font " + regular_path + " (package fonts-dejavu-core)");
  }
  if (bold_path.empty() ||
      FT_New_Face(impl->library, bold_path.c_str(), 0, &impl->bold.face) != 0) {
    impl->bold.face = nullptr;
  }
  return std::unique_ptr<TextRasterizer>(new TextRasterizer(std::move(impl)));
}

int TextRasterizer::Width(const std::string& utf8, int px, FontStyle style) {
  return impl_->Layout(DecodeUtf8(utf8), px, style, [](const Glyph&, int) {});
}

int TextRasterizer::LineHeight(int px, FontStyle style) {
  FT_Face face = impl_->Sized(style, px);
  const FT_Size_Metrics& m = face->size->metrics;
  return static_cast<int>((m.ascender + 63) >> 6) - static_cast<int>(m.descender >> 6);
}

int TextRasterizer::Ascent(int px, FontStyle style) {
  FT_Face face = impl_->Sized(style, px);
  return static_cast<int>((face->size->metrics.ascender + 63) >> 6);
}

std::string TextRasterizer::Fit(const std::string& utf8, int px, FontStyle style, int max_width) {
  if (Width(utf8, px, style) <= max_width) return utf8;
  // Cut at code point boundaries (bytes that are not UTF-8 continuation bytes).
  std::vector<size_t> cuts;
  for (size_t i = 1; i < utf8.size(); ++i) {
    if ((static_cast<unsigned char>(utf8[i]) & 0xC0) != 0x80) cuts.push_back(i);
  }
  const std::string ellipsis = "\u2026";
  // Widths grow with the prefix: binary search for the longest prefix that fits.
  size_t lo = 0, hi = cuts.size();  // prefixes cuts[0 .. lo) are known to fit
  while (lo < hi) {
    const size_t mid = lo + (hi - lo + 1) / 2;
    if (Width(utf8.substr(0, cuts[mid - 1]) + ellipsis, px, style) <= max_width) {
      lo = mid;
    } else {
      hi = mid - 1;
    }
  }
  if (lo > 0) return utf8.substr(0, cuts[lo - 1]) + ellipsis;
  return Width(ellipsis, px, style) <= max_width ? ellipsis : std::string();
}

TextBitmap TextRasterizer::Rasterize(const std::string& utf8, int px, FontStyle style) {
  const std::vector<uint32_t> cps = DecodeUtf8(utf8);
  TextBitmap bmp;
  const int width = impl_->Layout(cps, px, style, [](const Glyph&, int) {});
  bmp.origin_x = 1;
  bmp.w = width + 2;
  bmp.h = LineHeight(px, style);
  bmp.baseline = Ascent(px, style);
  bmp.coverage.assign(static_cast<size_t>(bmp.w) * static_cast<size_t>(bmp.h), 0);
  impl_->Layout(cps, px, style, [&bmp](const Glyph& g, int pen) {
    const int x0 = bmp.origin_x + pen + g.left;
    const int y0 = bmp.baseline - g.top;
    for (int gy = 0; gy < g.h; ++gy) {
      const int y = y0 + gy;
      if (y < 0 || y >= bmp.h) continue;
      for (int gx = 0; gx < g.w; ++gx) {
        const int x = x0 + gx;
        if (x < 0 || x >= bmp.w) continue;
        const uint8_t c =
            g.bitmap[static_cast<size_t>(gy) * static_cast<size_t>(g.w) + static_cast<size_t>(gx)];
        uint8_t& d = bmp.coverage[static_cast<size_t>(y) * static_cast<size_t>(bmp.w) +
                                  static_cast<size_t>(x)];
        d = std::max(d, c);
      }
    }
  });
  return bmp;
}

}  // namespace jointlab::render::internal
