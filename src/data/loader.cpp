#include "data/loader.h"

#include <torch/torch.h>

#include <array>
#include <atomic>
#include <condition_variable>
#include <cstring>
#include <exception>
#include <map>
#include <mutex>
#include <thread>

#include "util/cpus.h"
#include "util/error.h"
#include "util/random.h"
#include "util/load_governor.h"

namespace sq {

namespace {

// Seeds derived from (seed, epoch[, sample]); distinct tags keep the streams apart.
uint64_t order_seed(uint64_t seed, int epoch) {
  return splitmix64(splitmix64(seed ^ 0x6F72646572ULL) ^ static_cast<uint64_t>(epoch));
}
uint64_t sample_seed(uint64_t seed, int epoch, size_t index) {
  return splitmix64(splitmix64(splitmix64(seed ^ 0x6175676DULL) ^ static_cast<uint64_t>(epoch)) ^ index);
}


// k / 255 as the nearest float, exactly what 8-bit input quantization with scale 1/255 inverts.
const std::array<float, 256>& pixel_table() {
  static const std::array<float, 256> t = [] {
    std::array<float, 256> a{};
    for (int k = 0; k < 256; ++k) a[k] = static_cast<float>(k) / 255.0f;
    return a;
  }();
  return t;
}

struct Result {
  Batch batch;
  std::exception_ptr error;
};

}  // namespace

struct DataLoader::Impl {
  std::vector<Sample> samples;
  Camera camera;  // at the network input size
  ImageSize camera_image;  // the camera's own image size: every file must have it
  LoaderOptions opt;

  // State of the current epoch. `order` and `epoch` are written only while no worker runs.
  int epoch = -1;
  std::vector<size_t> order;
  int64_t n_batches = 0;

  std::mutex mu;
  std::condition_variable work_cv, ready_cv;
  int64_t next_claim = 0;  // next batch index a worker builds
  int64_t consumed = 0;    // batches handed out by next()
  std::map<int64_t, Result> ready;
  std::atomic<bool> stop{false};
  std::vector<std::thread> threads;

  int64_t batch_count() const {
    const int64_t n = static_cast<int64_t>(samples.size()), b = opt.batch_size * opt.shards;
    return opt.drop_last ? n / b : (n + b - 1) / b;
  }

  void stop_workers() {
    {
      std::lock_guard<std::mutex> lk(mu);
      stop = true;
    }
    work_cv.notify_all();
    for (auto& t : threads) t.join();
    threads.clear();
    stop = false;
  }

  void start(int e) {
    stop_workers();
    epoch = e;
    order.resize(samples.size());
    for (size_t i = 0; i < order.size(); ++i) order[i] = i;
    if (opt.shuffle) {
      std::mt19937_64 rng(order_seed(opt.seed, e));
      shuffle_in_place(order, rng);
    }
    n_batches = batch_count();
    ready.clear();
    next_claim = 0;
    consumed = 0;
    for (int i = 0; i < opt.workers; ++i) threads.emplace_back([this] { worker(); });
  }

  void worker() {
    for (;;) {
      int64_t b;
      {
        std::unique_lock<std::mutex> lk(mu);
        work_cv.wait(lk, [&] { return stop || (next_claim < n_batches && next_claim < consumed + opt.prefetch); });
        if (stop) return;
        b = next_claim++;
      }
      Result r;
      try {
        r.batch = build(b);
      } catch (...) {
        r.error = std::current_exception();
      }
      if (stop) return;
      {
        std::lock_guard<std::mutex> lk(mu);
        ready.emplace(b, std::move(r));
      }
      ready_cv.notify_all();
    }
  }

  // Batch `b` of the current epoch: a pure function of (samples, options, epoch, b).
  Batch build(int64_t b) const {
    const int64_t begin = (b * opt.shards + opt.shard) * opt.batch_size;
    const int64_t end = std::min<int64_t>(begin + opt.batch_size, static_cast<int64_t>(samples.size()));
    const int64_t count = end - begin, h = opt.image_size.h, w = opt.image_size.w;
    Batch out;
    out.images = torch::empty({count, 3, h, w}, torch::kFloat32);
    out.q = torch::zeros({count, 4}, torch::kFloat32);
    out.t = torch::zeros({count, 3}, torch::kFloat32);
    float* img = out.images.data_ptr<float>();
    float* qp = out.q.data_ptr<float>();
    float* tp = out.t.data_ptr<float>();
    const auto& lut = pixel_table();
    for (int64_t k = 0; k < count; ++k) {
      if (stop) return out;
      const size_t idx = order[begin + k];
      const Sample& s = samples[idx];
      cv::Mat g = load_gray(s.image_path, opt.image_size, camera_image);  // errors name the path
      Pose pose = s.pose;
      if (opt.augment) {
        try {
          std::mt19937_64 rng(sample_seed(opt.seed, epoch, idx));
          augment(g, pose, camera, opt.augment_options, rng);
        } catch (const std::exception& e) {
          SQ_FAIL("augmenting image '" << s.image_path << "': " << e.what());
        }
      }
      SQ_CHECK(g.type() == CV_8UC1 && g.rows == h && g.cols == w,
               "image '" << s.image_path << "' did not come out as " << h << "x" << w << " 8-bit gray");
      float* c0 = img + k * 3 * h * w;
      for (int64_t y = 0; y < h; ++y) {
        const uchar* row = g.ptr<uchar>(static_cast<int>(y));
        float* dst = c0 + y * w;
        for (int64_t x = 0; x < w; ++x) dst[x] = lut[row[x]];
      }
      std::memcpy(c0 + h * w, c0, sizeof(float) * h * w);
      std::memcpy(c0 + 2 * h * w, c0, sizeof(float) * h * w);
      if (s.has_label) {
        const auto q = quat_to_wxyz(pose.q);
        for (int i = 0; i < 4; ++i) qp[k * 4 + i] = static_cast<float>(q[i]);
        for (int i = 0; i < 3; ++i) tp[k * 3 + i] = static_cast<float>(pose.t[i]);
      }
      out.filenames.push_back(s.filename);
    }
    return out;
  }
};

DataLoader::DataLoader(std::vector<Sample> samples, Camera camera, LoaderOptions options)
    : impl_(std::make_unique<Impl>()) {
  SQ_CHECK(options.batch_size >= 1, "loader batch_size must be >= 1, got " << options.batch_size);
  SQ_CHECK(options.workers >= -1, "loader workers must be >= 0 (or -1: from the CPUs), got " << options.workers);
  if (options.workers < 0) options.workers = choose_workers(-1);
  SQ_CHECK(options.prefetch >= 1, "loader prefetch must be >= 1, got " << options.prefetch);
  SQ_CHECK(options.image_size.h >= 1 && options.image_size.w >= 1,
           "loader image size must be positive, got " << options.image_size.h << "x" << options.image_size.w);
  SQ_CHECK(camera.width > 0 && camera.height > 0, "loader camera size must be positive");
  SQ_CHECK(options.shards >= 1 && options.shard >= 0 && options.shard < options.shards,
           "loader shard " << options.shard << " of " << options.shards << ": need 0 <= shard < shards");
  SQ_CHECK(options.shards == 1 || options.drop_last, "a sharded loader must drop the last partial global batch");
  impl_->samples = std::move(samples);
  impl_->camera = camera.resized(options.image_size.w, options.image_size.h);
  impl_->camera_image = ImageSize{camera.height, camera.width};
  impl_->opt = options;
}

DataLoader::~DataLoader() { impl_->stop_workers(); }

void DataLoader::start_epoch(int epoch) { impl_->start(epoch); }

bool DataLoader::next(Batch& out) {
  // Between batches no parallel region runs on the consuming thread: where the threads
  // follow the other processes' use of the CPUs (util/load_governor.h).
  adapt_threads();
  Impl& m = *impl_;
  if (m.epoch < 0) m.start(0);
  if (m.consumed >= m.n_batches) return false;
  if (m.opt.workers == 0) {  // synchronous: build in the calling thread
    out = m.build(m.consumed);
    ++m.consumed;
    return true;
  }
  std::unique_lock<std::mutex> lk(m.mu);
  m.ready_cv.wait(lk, [&] { return m.ready.count(m.consumed) > 0; });
  auto it = m.ready.find(m.consumed);
  if (it->second.error) std::rethrow_exception(it->second.error);  // stays: later calls throw again
  out = std::move(it->second.batch);
  m.ready.erase(it);
  ++m.consumed;
  lk.unlock();
  m.work_cv.notify_all();
  return true;
}

int64_t DataLoader::batches_per_epoch() const { return impl_->batch_count(); }

size_t DataLoader::size() const { return impl_->samples.size(); }

}  // namespace sq
