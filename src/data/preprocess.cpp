#include "data/preprocess.h"

#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <regex>
#include <vector>

#include "util/error.h"

namespace sq {

ImageSize parse_image_size(const std::string& text) {
  static const std::regex re(R"(^\s*(\d{1,5})\s*[xX]\s*(\d{1,5})\s*$)");
  std::smatch m;
  SQ_CHECK(std::regex_match(text, m, re),
           "image size '" << text << "' is not of the form HxW with positive integers (e.g. 240x240)");
  ImageSize s;
  s.h = std::stoi(m[1].str());
  s.w = std::stoi(m[2].str());
  SQ_CHECK(s.h >= 1 && s.w >= 1 && s.h <= 16384 && s.w <= 16384,
           "image size '" << text << "': H and W of HxW must be in 1..16384");
  return s;
}

namespace {

// Width and height from the header of a JPEG (SOFn marker) or PNG (IHDR); false when
// the format is another one or the header cannot be parsed.
bool header_size(const std::vector<uchar>& b, int& w, int& h) {
  const size_t n = b.size();
  if (n >= 24 && b[0] == 0x89 && b[1] == 'P' && b[2] == 'N' && b[3] == 'G') {
    auto be32 = [&](size_t o) { return (int(b[o]) << 24) | (int(b[o + 1]) << 16) | (int(b[o + 2]) << 8) | int(b[o + 3]); };
    w = be32(16);
    h = be32(20);
    return w > 0 && h > 0;
  }
  if (n < 4 || b[0] != 0xFF || b[1] != 0xD8) return false;
  size_t i = 2;
  while (i + 9 < n) {
    if (b[i] != 0xFF) return false;
    const uchar marker = b[i + 1];
    if (marker == 0xFF) {  // fill byte
      ++i;
      continue;
    }
    if (marker == 0xD8 || marker == 0x01 || (marker >= 0xD0 && marker <= 0xD7)) {  // no length
      i += 2;
      continue;
    }
    const size_t len = (size_t(b[i + 2]) << 8) | b[i + 3];
    const bool sof = marker >= 0xC0 && marker <= 0xCF && marker != 0xC4 && marker != 0xC8 && marker != 0xCC;
    if (sof) {
      h = (int(b[i + 5]) << 8) | b[i + 6];
      w = (int(b[i + 7]) << 8) | b[i + 8];
      return w > 0 && h > 0;
    }
    if (marker == 0xDA || len < 2) return false;  // start of scan before any frame header
    i += 2 + len;
  }
  return false;
}

std::vector<uchar> read_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  SQ_CHECK(in.good(), "cannot read image '" << path << "' (missing or unreadable)");
  const std::streamsize size = in.tellg();
  SQ_CHECK(size > 0, "image '" << path << "' is empty");
  std::vector<uchar> buf(static_cast<size_t>(size));
  in.seekg(0);
  in.read(reinterpret_cast<char*>(buf.data()), size);
  SQ_CHECK(in.good(), "cannot read image '" << path << "'");
  return buf;
}

}  // namespace

cv::Mat load_gray(const std::string& path, ImageSize size, std::optional<ImageSize> camera) {
  SQ_CHECK(size.h > 0 && size.w > 0, "load_gray('" << path << "'): target size must be positive");
  const std::vector<uchar> buf = read_bytes(path);
  int flags = cv::IMREAD_GRAYSCALE;
  int w = 0, h = 0;
  if (header_size(buf, w, h)) {
    // The reduced decoders produce ceil(w / k) x ceil(h / k).
    for (auto [k, f] : {std::pair{8, cv::IMREAD_REDUCED_GRAYSCALE_8}, std::pair{4, cv::IMREAD_REDUCED_GRAYSCALE_4},
                        std::pair{2, cv::IMREAD_REDUCED_GRAYSCALE_2}}) {
      if ((w + k - 1) / k >= size.w && (h + k - 1) / k >= size.h) {
        flags = f;
        break;
      }
    }
  }
  cv::Mat img = cv::imdecode(buf, flags);
  if (flags != cv::IMREAD_GRAYSCALE && !img.empty() && (img.cols < size.w || img.rows < size.h))
    img = cv::imdecode(buf, cv::IMREAD_GRAYSCALE);  // a decoder that rounded down: decode in full
  SQ_CHECK(!img.empty(), "cannot decode image '" << path << "' (not a JPEG/PNG/... file OpenCV can read)");
  if (camera) {
    // Intrinsics (and so poses and augmentation) hold for the camera's image size only.
    if (flags == cv::IMREAD_GRAYSCALE) w = img.cols, h = img.rows;
    SQ_CHECK(w == camera->w && h == camera->h,
             "image '" << path << "' is " << w << "x" << h << " pixels; the dataset's camera.json says " << camera->w
                       << "x" << camera->h << " (Nu x Nv): every image must have the camera's size");
  }
  if (img.depth() != CV_8U) {
    cv::Mat tmp;
    img.convertTo(tmp, CV_8U, img.depth() == CV_16U ? 1.0 / 257.0 : 1.0);
    img = tmp;
  }
  if (img.cols == size.w && img.rows == size.h) return img;
  cv::Mat out;
  cv::resize(img, out, cv::Size(size.w, size.h), 0, 0, cv::INTER_AREA);
  return out;
}

}  // namespace sq
