// PNG encoding and decoding with libpng, in memory. libpng reports errors by longjmp: the
// functions below keep every C++ object they own outside the setjmp frames.
#include "jointlab/render/png.h"

#include <png.h>

#include <csetjmp>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

namespace jointlab::render {
namespace {

struct PngError {
  char message[256] = {0};
};

void OnError(png_structp png, png_const_charp msg) {
  auto* err = static_cast<PngError*>(png_get_error_ptr(png));
  if (err != nullptr) std::snprintf(err->message, sizeof err->message, "%s", msg);
  png_longjmp(png, 1);
}

void OnWarning(png_structp, png_const_charp) {}

struct WriteSink {
  std::vector<uint8_t>* out;
};

void OnWrite(png_structp png, png_bytep data, png_size_t length) {
  auto* sink = static_cast<WriteSink*>(png_get_io_ptr(png));
  sink->out->insert(sink->out->end(), data, data + length);
}

void OnFlush(png_structp) {}

struct ReadSource {
  const uint8_t* data;
  size_t size;
  size_t pos;
};

void OnRead(png_structp png, png_bytep out, png_size_t length) {
  auto* src = static_cast<ReadSource*>(png_get_io_ptr(png));
  if (src->size - src->pos < length) png_error(png, "unexpected end of PNG data");
  std::memcpy(out, src->data + src->pos, length);
  src->pos += length;
}

// rows: one pointer per row, already laid out for `color_type`. Returns false with err set.
bool WriteRows(png_bytep* rows, int width, int height, int color_type, int level, WriteSink* sink,
               PngError* err) {
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, err, OnError, OnWarning);
  if (png == nullptr) return false;
  png_infop info = png_create_info_struct(png);
  if (info == nullptr) {
    png_destroy_write_struct(&png, nullptr);
    return false;
  }
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    return false;
  }
  png_set_write_fn(png, sink, OnWrite, OnFlush);
  png_set_compression_level(png, level);
  png_set_filter(png, PNG_FILTER_TYPE_BASE, PNG_FILTER_UP);
  png_set_IHDR(png, info, static_cast<png_uint_32>(width), static_cast<png_uint_32>(height), 8,
               color_type, PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_BASE, PNG_FILTER_TYPE_BASE);
  png_write_info(png, info);
  png_write_image(png, rows);
  png_write_end(png, nullptr);
  png_destroy_write_struct(&png, &info);
  return true;
}

// Reads the whole image into `image` as 8-bit RGBA. Returns false with err set.
bool ReadImage(ReadSource* src, Image* image, PngError* err) {
  png_structp png = png_create_read_struct(PNG_LIBPNG_VER_STRING, err, OnError, OnWarning);
  if (png == nullptr) return false;
  png_infop info = png_create_info_struct(png);
  if (info == nullptr) {
    png_destroy_read_struct(&png, nullptr, nullptr);
    return false;
  }
  // Row pointers live in memory allocated by libpng-independent malloc so that nothing with a
  // destructor is alive across the longjmp.
  png_bytep* volatile rows = nullptr;
  if (setjmp(png_jmpbuf(png))) {
    std::free(rows);
    png_destroy_read_struct(&png, &info, nullptr);
    return false;
  }
  png_set_read_fn(png, src, OnRead);
  png_read_info(png, info);
  const png_uint_32 w = png_get_image_width(png, info);
  const png_uint_32 h = png_get_image_height(png, info);
  if (w == 0 || h == 0 || w > 65536 || h > 65536) png_error(png, "image size out of range");
  png_set_expand(png);
  png_set_strip_16(png);
  png_set_gray_to_rgb(png);
  png_set_add_alpha(png, 0xff, PNG_FILLER_AFTER);
  png_set_interlace_handling(png);
  png_read_update_info(png, info);
  if (png_get_rowbytes(png, info) != static_cast<size_t>(w) * 4) {
    png_error(png, "unexpected row layout");
  }
  image->width = static_cast<int>(w);
  image->height = static_cast<int>(h);
  image->rgba.assign(static_cast<size_t>(w) * h * 4, 0);  // no throw expected for <= 16 GiB
  rows = static_cast<png_bytep*>(std::malloc(sizeof(png_bytep) * h));
  if (rows == nullptr) png_error(png, "out of memory");
  for (png_uint_32 y = 0; y < h; ++y) rows[y] = image->rgba.data() + static_cast<size_t>(y) * w * 4;
  png_read_image(png, rows);
  png_read_end(png, nullptr);
  std::free(rows);
  png_destroy_read_struct(&png, &info, nullptr);
  return true;
}

}  // namespace

Result<std::vector<uint8_t>> EncodePng(const Image& image, int compression_level) {
  if (image.width <= 0 || image.height <= 0) {
    return Status::Invalid("image", "must have a positive size");
  }
  const size_t w = static_cast<size_t>(image.width);
  const size_t h = static_cast<size_t>(image.height);
  if (image.rgba.size() != w * h * 4) {
    return Status::Invalid("image.rgba", "must hold width * height * 4 bytes");
  }
  if (compression_level < 0 || compression_level > 9) {
    return Status::Invalid("compression_level", "must be in 0..9");
  }
  bool opaque = true;
  for (size_t i = 3; i < image.rgba.size(); i += 4) {
    if (image.rgba[i] != 255) {
      opaque = false;
      break;
    }
  }
  std::vector<uint8_t> packed;
  std::vector<png_bytep> rows(h);
  if (opaque) {
    packed.resize(w * h * 3);
    const uint8_t* s = image.rgba.data();
    uint8_t* d = packed.data();
    for (size_t i = 0; i < w * h; ++i, s += 4, d += 3) {
      d[0] = s[0];
      d[1] = s[1];
      d[2] = s[2];
    }
    for (size_t y = 0; y < h; ++y) rows[y] = packed.data() + y * w * 3;
  } else {
    packed = image.rgba;
    for (size_t y = 0; y < h; ++y) rows[y] = packed.data() + y * w * 4;
  }
  std::vector<uint8_t> out;
  out.reserve(w * h / 8 + 1024);
  WriteSink sink{&out};
  PngError err;
  if (!WriteRows(rows.data(), image.width, image.height,
                 opaque ? PNG_COLOR_TYPE_RGB : PNG_COLOR_TYPE_RGB_ALPHA, compression_level, &sink,
                 &err)) {
    return Status(StatusCode::kInternal, std::string("PNG encoding failed: ") + err.message);
  }
  return out;
}

Result<Image> DecodePng(const std::vector<uint8_t>& png) {
  if (png.size() < 8 || png_sig_cmp(png.data(), 0, 8) != 0) {
    return Status::Invalid("png", "not a PNG (bad signature)");
  }
  ReadSource src{png.data(), png.size(), 0};
  Image image;
  PngError err;
  if (!ReadImage(&src, &image, &err)) {
    return Status::Invalid("png", std::string("cannot decode: ") + err.message);
  }
  return image;
}

}  // namespace jointlab::render
