// Scene sampling and dataset writing for `spacequant render` (data/render.h).
#include "data/render.h"

#include <atomic>
#include <cmath>
#include <exception>
#include <filesystem>
#include <mutex>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <thread>

#include "data/dataset.h"
#include "util/cpus.h"
#include "util/error.h"
#include "util/random.h"
#include "util/fs.h"
#include "util/progress.h"

namespace sq {
namespace {

constexpr const char* kRendererVersion = "synth-1";


// A small generator whose output is fixed by its seed on every platform (the standard
// library's distributions are not).
class Rng {
 public:
  explicit Rng(uint64_t seed) : s_(seed) {}
  uint64_t next() { return splitmix64(s_ += kGoldenGamma); }
  double uniform() { return static_cast<double>(next() >> 11) * 0x1.0p-53; }  // [0, 1)
  double uniform(double a, double b) { return a + (b - a) * uniform(); }
  Eigen::Vector3d unit_vector() {  // uniform on the sphere
    const double z = uniform(-1, 1), phi = uniform(0, 2 * M_PI), r = std::sqrt(1 - z * z);
    return {r * std::cos(phi), r * std::sin(phi), z};
  }

 private:
  uint64_t s_;
};

// q = q_d (x) nominal, q_d uniform (Haar) among rotations of angle <= spread: axis
// uniform, angle by rejection from density sin^2(angle / 2). spread = pi is all of SO(3).
Eigen::Quaterniond sample_orientation(Rng& rng, double spread, const Eigen::Quaterniond& nominal) {
  const Eigen::Vector3d axis = rng.unit_vector();
  const double top = std::pow(std::sin(spread / 2), 2);
  double angle = 0;
  if (spread > 0) {
    do {
      angle = rng.uniform(0, spread);
    } while (rng.uniform() * top > std::pow(std::sin(angle / 2), 2));
  }
  Eigen::Quaterniond q = Eigen::Quaterniond(Eigen::AngleAxisd(angle, axis)) * nominal.normalized();
  q.normalize();
  if (q.w() < 0) q.coeffs() = -q.coeffs();  // labels use the hemisphere q0 >= 0
  return q;
}

std::string image_name(int number) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "img%06d.jpg", number);
  return buf;
}

nlohmann::json options_to_json(const RenderOptions& o) {
  return {{"renderer", kRendererVersion},
          {"count", o.count},
          {"test_count", o.test_count},
          {"size", {o.width, o.height}},
          {"seed", o.seed},
          {"distance", {o.min_distance, o.max_distance}},
          {"orientation_spread_deg", o.orientation_spread_deg},
          {"nominal_q", quat_to_wxyz(o.nominal.normalized())},
          {"background", o.background_prob},
          {"noise", o.noise_sigma},
          {"jpeg_quality", o.jpeg_quality}};
}

}  // namespace

void validate(const RenderOptions& o) {
  SQ_CHECK(!o.out_dir.empty(), "--out DIR is required");
  SQ_CHECK(o.count >= 1, "--count " << o.count << " must be >= 1");
  SQ_CHECK(o.test_count >= -1, "--test-count " << o.test_count << " must be >= 0");
  SQ_CHECK(o.width >= 16 && o.height >= 16 && o.width <= 16384 && o.height <= 16384,
           "--size " << o.width << "x" << o.height << " is out of range (width and height in 16..16384)");
  // 2 m keeps the whole model (radius 1.44 m) in front of the camera at any attitude
  // anywhere in the SPEED field of view (half diagonal 20.6 deg).
  constexpr double kMinDistance = 2.0;
  SQ_CHECK(std::isfinite(o.min_distance) && std::isfinite(o.max_distance) && o.min_distance <= o.max_distance,
           "--distance " << o.min_distance << "," << o.max_distance << " needs MIN <= MAX (metres)");
  SQ_CHECK(o.min_distance >= kMinDistance, "--distance " << o.min_distance << "," << o.max_distance
                                                         << ": MIN must be >= " << kMinDistance << " m");
  SQ_CHECK(o.orientation_spread_deg >= 0 && o.orientation_spread_deg <= 180,
           "--orientation-spread " << o.orientation_spread_deg << " must be in [0, 180] degrees");
  SQ_CHECK(o.background_prob >= 0 && o.background_prob <= 1,
           "--background " << o.background_prob << " must be a probability in [0, 1]");
  SQ_CHECK(o.noise_sigma >= 0 && o.noise_sigma <= 255,
           "--noise " << o.noise_sigma << " must be in [0, 255] gray levels");
  SQ_CHECK(o.jpeg_quality >= 1 && o.jpeg_quality <= 100,
           "--jpeg-quality " << o.jpeg_quality << " must be in 1..100");
  SQ_CHECK(o.threads >= 0, "--threads " << o.threads << " must be >= 0 (0 = all cores)");
}

uint64_t render_image_seed(uint64_t seed, RenderSplit split, int index) {
  uint64_t h = splitmix64(seed);
  h = splitmix64(h ^ (static_cast<uint64_t>(split) + 1) * 0xd1b54a32d192ed03ULL);
  return splitmix64(h ^ (static_cast<uint64_t>(index) + 1) * 0xaef17502108ef2d9ULL);
}

RenderScene sample_scene(const RenderOptions& o, const Camera& cam, RenderSplit split, int index) {
  Rng rng(render_image_seed(o.seed, split, index));
  RenderScene s;
  s.pose.q = sample_orientation(rng, o.orientation_spread_deg * M_PI / 180.0, o.nominal);
  // Distance along a ray through a random pixel; the margin keeps the projected centre
  // at least one projected model radius (5%..45% of the image) from the border, so the
  // whole spacecraft is in view wherever it fits.
  const double d = rng.uniform(o.min_distance, o.max_distance);
  const double r = spacecraft_mesh().radius;
  const double mu = std::clamp(cam.fx * r / d, 0.05 * cam.width, 0.45 * cam.width);
  const double mv = std::clamp(cam.fy * r / d, 0.05 * cam.height, 0.45 * cam.height);
  const double u = rng.uniform(mu - 0.5, cam.width - 0.5 - mu);
  const double v = rng.uniform(mv - 0.5, cam.height - 0.5 - mv);
  s.pose.t = Eigen::Vector3d((u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, 1.0).normalized() * d;
  // Sun mostly behind the camera (front lit), sometimes from the side or slightly behind.
  do {
    s.sun = rng.unit_vector();
  } while (s.sun.z() > 0.3);
  s.ambient = rng.uniform(0.04, 0.10);
  s.exposure = rng.uniform(0.9, 1.4);
  s.background = rng.uniform() < o.background_prob;
  s.noise_sigma = o.noise_sigma;
  s.seed = rng.next();
  return s;
}

void render_dataset(const RenderOptions& opts) {
  RenderOptions o = opts;
  validate(o);
  if (o.test_count < 0) o.test_count = o.count / 10;
  const Camera cam = Camera::speed().resized(o.width, o.height);

  prepare_output_dir(o.out_dir, o.force, "synth output directory");
  const std::string train_dir = join_path(o.out_dir, "images/train");
  const std::string test_dir = join_path(o.out_dir, "images/test");
  for (const auto& d : {train_dir, test_dir}) {
    std::error_code ec;
    std::filesystem::create_directories(d, ec);
    SQ_CHECK(!ec, "cannot create '" << d << "': " << ec.message());
  }
  write_json_atomic(join_path(o.out_dir, "camera.json"), camera_to_json(cam));

  struct Job {
    RenderSplit split;
    int index;    // within the split
    int number;   // in the file name, unique across splits
  };
  std::vector<Job> jobs;
  for (int i = 0; i < o.count; ++i) jobs.push_back({RenderSplit::Train, i, i + 1});
  for (int i = 0; i < o.test_count; ++i) jobs.push_back({RenderSplit::Test, i, o.count + i + 1});
  std::vector<Sample> train(o.count), test(o.test_count);

  const std::vector<int> jpeg = {cv::IMWRITE_JPEG_QUALITY, o.jpeg_quality};
  std::atomic<size_t> next{0};
  std::atomic<bool> failed{false};
  std::exception_ptr error;
  std::mutex mu;
  Progress progress("synth", static_cast<int64_t>(jobs.size()), "img");

  auto worker = [&] {
    try {
      for (size_t k; !failed && (k = next++) < jobs.size();) {
        const Job& job = jobs[k];
        const RenderScene scene = sample_scene(o, cam, job.split, job.index);
        const cv::Mat img = render_image(cam, scene);
        std::vector<uchar> bytes;
        SQ_CHECK(cv::imencode(".jpg", img, bytes, jpeg), "JPEG encoding failed");
        Sample& s = job.split == RenderSplit::Train ? train[job.index] : test[job.index];
        s.filename = image_name(job.number);
        s.image_path = join_path(job.split == RenderSplit::Train ? train_dir : test_dir, s.filename);
        s.pose = scene.pose;
        s.has_label = true;
        write_file_atomic(s.image_path, std::string(bytes.begin(), bytes.end()));
        if (o.progress) {
          std::lock_guard<std::mutex> lock(mu);
          progress.update(1);
        }
      }
    } catch (...) {
      std::lock_guard<std::mutex> lock(mu);
      if (!error) error = std::current_exception();
      failed = true;
    }
  };
  const int n_threads = std::max(1, std::min<int>(choose_threads(o.threads).threads,
                                                  static_cast<int>(jobs.size())));
  std::vector<std::thread> pool;
  for (int i = 0; i < n_threads; ++i) pool.emplace_back(worker);
  for (auto& th : pool) th.join();
  if (error) std::rethrow_exception(error);
  if (o.progress) progress.finish();

  // Labels last: a label file only appears once all its images exist.
  write_label_file(join_path(o.out_dir, "train.json"), train);
  write_label_file(join_path(o.out_dir, "test.json"), test);
  write_json_atomic(join_path(o.out_dir, "synth.json"), options_to_json(o));
}

}  // namespace sq
