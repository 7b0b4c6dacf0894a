// Helpers shared by the tests of src/data: a temporary folder removed on destruction
// and tiny SPEED / SPEED+ datasets written into it.
#pragma once

#include <unistd.h>

#include <atomic>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "data/dataset.h"
#include "data/pose.h"
#include "util/fs.h"

namespace sqtest {

namespace fs = std::filesystem;

// A fresh folder per instance (pid + counter: other engineers run tests at the same time).
class TempDir {
 public:
  explicit TempDir(const std::string& tag) {
    static std::atomic<int> counter{0};
    path_ = (fs::temp_directory_path() /
             ("sq_data_" + tag + "_" + std::to_string(::getpid()) + "_" + std::to_string(counter++)))
                .string();
    fs::remove_all(path_);
    fs::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  const std::string& path() const { return path_; }
  std::string operator/(const std::string& rel) const { return (fs::path(path_) / rel).string(); }

 private:
  std::string path_;
};

inline void write_json(const std::string& path, const nlohmann::json& j) {
  fs::create_directories(fs::path(path).parent_path());
  sq::write_json_atomic(path, j);
}

// A textured 8-bit gray image that differs per index.
inline cv::Mat test_image(int w, int h, int index) {
  cv::Mat m(h, w, CV_8UC1);
  cv::RNG rng(1234 + index);
  rng.fill(m, cv::RNG::UNIFORM, 0, 256);
  return m;
}

inline sq::Pose test_pose(int i) {
  sq::Pose p;
  p.q = sq::quat_from_euler_zyx(0.3 * i - 1.0, 0.1 * i - 0.5, 0.2 * i + 0.1);
  p.t = Eigen::Vector3d(0.1 * i - 0.4, 0.05 * i - 0.2, 5.0 + i);
  return p;
}

// SPEED layout: ROOT/train.json (n labeled), ROOT/test.json (n_test unlabeled),
// ROOT/images/{train,test}/imgNNNNNN.png (PNG: lossless, so tests can compare pixels).
inline std::vector<sq::Sample> write_speed_dataset(const std::string& root, int n, int n_test, int w = 64,
                                                   int h = 40, const std::string& ext = ".png") {
  fs::create_directories(fs::path(root) / "images" / "train");
  fs::create_directories(fs::path(root) / "images" / "test");
  std::vector<sq::Sample> train;
  for (int i = 0; i < n; ++i) {
    sq::Sample s;
    char name[32];
    std::snprintf(name, sizeof name, "img%06d%s", i + 1, ext.c_str());
    s.filename = name;
    s.image_path = (fs::path(root) / "images" / "train" / name).string();
    s.pose = test_pose(i);
    s.has_label = true;
    cv::imwrite(s.image_path, test_image(w, h, i));
    train.push_back(s);
  }
  sq::write_label_file((fs::path(root) / "train.json").string(), train);
  nlohmann::json test = nlohmann::json::array();
  for (int i = 0; i < n_test; ++i) {
    char name[32];
    std::snprintf(name, sizeof name, "img%06d%s", n + i + 1, ext.c_str());
    test.push_back({{"filename", name}});
    cv::imwrite((fs::path(root) / "images" / "test" / name).string(), test_image(w, h, 1000 + i));
  }
  write_json((fs::path(root) / "test.json").string(), test);
  return train;
}

}  // namespace sqtest
