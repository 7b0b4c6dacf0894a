// Network input: grayscale, replicated to 3 channels, resized to H x W, values in
// [0, 1] (k/255 exactly, no mean/std), so 8-bit input quantization with scale 1/255
// is exact.
#pragma once

#include <opencv2/core.hpp>
#include <optional>
#include <string>

namespace sq {

struct ImageSize {
  int h = 240, w = 240;
};
// "HxW" (e.g. "240x240"); errors name the value and the expected form.
ImageSize parse_image_size(const std::string& text);

// Decodes an image file as 8-bit grayscale at h x w. Uses IMREAD_REDUCED_GRAYSCALE_2/4/8
// when the reduced image is still at least the target size (much faster decoding),
// then resizes with INTER_AREA. Throws naming the path when it cannot be read, or when
// `camera` (the dataset's camera.json size) is given and the file has another size.
cv::Mat load_gray(const std::string& path, ImageSize size, std::optional<ImageSize> camera = std::nullopt);

}  // namespace sq
