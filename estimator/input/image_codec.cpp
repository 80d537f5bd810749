#include "estimator/input/image_codec.h"

#include <png.h>
#include <zlib.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <memory>

#include "estimator/input/io.h"

namespace ss::io {

namespace {

struct FileCloser {
  void operator()(FILE* f) const {
    if (f) std::fclose(f);
  }
};
using File = std::unique_ptr<FILE, FileCloser>;

// libpng reports errors through longjmp; nothing with a destructor may live
// between setjmp and the libpng calls (the vectors below are sized before).
void png_error_silent(png_structp png, png_const_charp) { png_longjmp(png, 1); }
void png_warning_silent(png_structp, png_const_charp) {}

CodecResult decode_png(FILE* f, BgrPixels& out) {
  png_structp png = png_create_read_struct(PNG_LIBPNG_VER_STRING, nullptr, png_error_silent, png_warning_silent);
  if (!png) return CodecResult::Corrupt;
  png_infop info = png_create_info_struct(png);
  png_infop end = png_create_info_struct(png);
  std::vector<png_bytep> rows;
  CodecResult result = CodecResult::Corrupt;
  if (info && end && setjmp(png_jmpbuf(png)) == 0) {
    png_init_io(png, f);
    png_read_info(png, info);
    png_uint_32 w = 0, h = 0;
    int depth = 0, color = 0;
    png_get_IHDR(png, info, &w, &h, &depth, &color, nullptr, nullptr, nullptr);
    // The transforms cv::imread(IMREAD_COLOR) asks libpng for (OpenCV 4.6,
    // grfmt_png.cpp), in its order, so the pixels are the same: 16 -> 8 bits
    // by dropping the low byte, alpha dropped, palette and low-bit grey
    // expanded, grey replicated, colour delivered as BGR.
    if (depth == 16) png_set_strip_16(png);
    png_set_strip_alpha(png);
    if (color == PNG_COLOR_TYPE_PALETTE) png_set_palette_to_rgb(png);
    if ((color & PNG_COLOR_MASK_COLOR) == 0 && depth < 8) png_set_expand_gray_1_2_4_to_8(png);
    if ((color & PNG_COLOR_MASK_COLOR) || color == PNG_COLOR_TYPE_PALETTE)
      png_set_bgr(png);
    else
      png_set_gray_to_rgb(png);
    png_set_interlace_handling(png);
    png_read_update_info(png, info);
    if (w == 0 || h == 0 || w > (1u << 15) || h > (1u << 15) || png_get_rowbytes(png, info) != size_t(w) * 3 ||
        png_get_channels(png, info) != 3) {
      result = CodecResult::NotHandled;  // a layout we do not expect: OpenCV decides
    } else {
      out.width = int(w);
      out.height = int(h);
      out.bgr.resize(size_t(w) * h * 3);
      rows.resize(h);
      for (png_uint_32 y = 0; y < h; ++y) rows[y] = out.bgr.data() + size_t(y) * w * 3;
      png_read_image(png, rows.data());
      png_read_end(png, end);
      // imread turns the picture by an EXIF orientation (a PNG eXIf chunk);
      // such files are left to OpenCV rather than turned here.
      const bool exif = png_get_valid(png, info, PNG_INFO_eXIf) || png_get_valid(png, end, PNG_INFO_eXIf);
      result = exif ? CodecResult::NotHandled : CodecResult::Ok;
    }
  }
  png_destroy_read_struct(&png, info ? &info : nullptr, end ? &end : nullptr);
  return result;
}

CodecResult encode_png(FILE* f, const uint8_t* bgr, int width, int height) {
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, nullptr, png_error_silent, png_warning_silent);
  if (!png) return CodecResult::Corrupt;
  png_infop info = png_create_info_struct(png);
  std::vector<png_bytep> rows(static_cast<size_t>(height));
  for (int y = 0; y < height; ++y) rows[size_t(y)] = const_cast<png_bytep>(bgr + size_t(y) * width * 3);
  CodecResult result = CodecResult::Corrupt;
  if (info && setjmp(png_jmpbuf(png)) == 0) {
    png_init_io(png, f);
    // cv::imwrite's defaults (OpenCV 4.6, no parameters given): the SUB
    // filter, zlib level 1 and the RLE strategy. The same settings give the
    // same bytes, which the output pins fingerprint.
    png_set_filter(png, PNG_FILTER_TYPE_BASE, PNG_FILTER_SUB);
    png_set_compression_level(png, Z_BEST_SPEED);
    png_set_compression_strategy(png, Z_RLE);
    png_set_IHDR(png, info, png_uint_32(width), png_uint_32(height), 8, PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE,
                 PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
    png_write_info(png, info);
    png_set_bgr(png);
    png_write_image(png, rows.data());
    png_write_end(png, info);
    result = CodecResult::Ok;
  }
  png_destroy_write_struct(&png, info ? &info : nullptr);
  return result;
}

// Binary PNM header: magic, width, height, maxval, each separated by
// whitespace with '#' comments, then exactly one whitespace byte.
bool pnm_number(FILE* f, long& v) {
  int c = std::fgetc(f);
  for (;;) {
    if (c == '#') {
      while (c != EOF && c != '\n') c = std::fgetc(f);
    } else if (c == ' ' || c == '\t' || c == '\n' || c == '\r' || c == '\v' || c == '\f') {
      c = std::fgetc(f);
    } else {
      break;
    }
  }
  if (c < '0' || c > '9') return false;
  v = 0;
  while (c >= '0' && c <= '9') {
    v = v * 10 + (c - '0');
    if (v > (1L << 24)) return false;
    c = std::fgetc(f);
  }
  // the single whitespace byte after the number (after maxval: before the raster)
  return c == ' ' || c == '\t' || c == '\n' || c == '\r' || c == '\v' || c == '\f';
}

CodecResult decode_pnm(FILE* f, BgrPixels& out) {
  char magic[2];
  if (std::fread(magic, 1, 2, f) != 2 || magic[0] != 'P') return CodecResult::NotHandled;
  const bool colour = magic[1] == '6';
  if (!colour && magic[1] != '5') return CodecResult::NotHandled;  // ASCII or bitmap PNM: OpenCV's
  long w = 0, h = 0, maxval = 0;
  if (!pnm_number(f, w) || !pnm_number(f, h) || !pnm_number(f, maxval)) return CodecResult::Corrupt;
  if (maxval != 255) return CodecResult::NotHandled;  // imread rescales other ranges; leave that to it
  if (w <= 0 || h <= 0 || w > (1L << 15) || h > (1L << 15)) return CodecResult::Corrupt;
  const size_t n = size_t(w) * size_t(h);
  out.width = int(w);
  out.height = int(h);
  out.bgr.resize(n * 3);
  if (colour) {
    if (std::fread(out.bgr.data(), 1, n * 3, f) != n * 3) return CodecResult::Corrupt;
    for (size_t i = 0; i < n; ++i) std::swap(out.bgr[3 * i], out.bgr[3 * i + 2]);  // RGB -> BGR
  } else {
    std::vector<uint8_t> grey(n);
    if (std::fread(grey.data(), 1, n, f) != n) return CodecResult::Corrupt;
    for (size_t i = 0; i < n; ++i) out.bgr[3 * i] = out.bgr[3 * i + 1] = out.bgr[3 * i + 2] = grey[i];
  }
  return CodecResult::Ok;
}

CodecResult encode_ppm(FILE* f, const uint8_t* bgr, int width, int height) {
  if (std::fprintf(f, "P6\n%d %d\n255\n", width, height) < 0) return CodecResult::Corrupt;
  std::vector<uint8_t> row(size_t(width) * 3);
  for (int y = 0; y < height; ++y) {
    const uint8_t* src = bgr + size_t(y) * width * 3;
    for (int x = 0; x < width; ++x) {
      row[3 * x] = src[3 * x + 2];
      row[3 * x + 1] = src[3 * x + 1];
      row[3 * x + 2] = src[3 * x];
    }
    if (std::fwrite(row.data(), 1, row.size(), f) != row.size()) return CodecResult::Corrupt;
  }
  return CodecResult::Ok;
}

}  // namespace

CodecResult decode_builtin(const std::string& path, BgrPixels& out) {
  const std::string ext = lower_extension(path);
  const bool png = ext == ".png", pnm = ext == ".ppm" || ext == ".pgm" || ext == ".pnm";
  if (!png && !pnm) return CodecResult::NotHandled;
  File f(std::fopen(path.c_str(), "rb"));
  if (!f) return CodecResult::Corrupt;
  if (png) {
    // imread goes by content, not by name: a file named .png that is not one
    // is for OpenCV to recognise (or reject).
    uint8_t sig[8];
    if (std::fread(sig, 1, 8, f.get()) != 8 || png_sig_cmp(sig, 0, 8) != 0) return CodecResult::NotHandled;
    std::rewind(f.get());
    return decode_png(f.get(), out);
  }
  return decode_pnm(f.get(), out);
}

CodecResult encode_builtin(const std::string& path, const uint8_t* bgr, int width, int height) {
  const std::string ext = lower_extension(path);
  if (ext != ".png" && ext != ".ppm") return CodecResult::NotHandled;
  File f(std::fopen(path.c_str(), "wb"));
  if (!f) return CodecResult::Corrupt;
  CodecResult r = ext == ".png" ? encode_png(f.get(), bgr, width, height) : encode_ppm(f.get(), bgr, width, height);
  if (std::fclose(f.release()) != 0) r = CodecResult::Corrupt;
  return r;
}

}  // namespace ss::io
