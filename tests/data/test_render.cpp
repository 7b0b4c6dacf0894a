// Tests of data/render.h and `spacequant render`.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "data/camera.h"
#include "data/dataset.h"
#include "data/pose.h"
#include "data/render.h"
#include "util/error.h"
#include "util/fs.h"

namespace fs = std::filesystem;
using ::testing::HasSubstr;

namespace {

std::string temp_dir(const std::string& name) {
  const fs::path p = fs::temp_directory_path() / ("sq_synth_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(p);
  return p.string();
}

sq::RenderOptions small_options(const std::string& out) {
  sq::RenderOptions o;
  o.out_dir = out;
  o.count = 6;
  o.test_count = 3;
  o.width = 160;
  o.height = 100;
  o.seed = 7;
  o.threads = 2;
  o.progress = false;
  return o;
}

// Every regular file under `dir` (relative path -> bytes).
std::map<std::string, std::string> read_tree(const std::string& dir) {
  std::map<std::string, std::string> files;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    if (e.is_regular_file()) files[fs::relative(e.path(), dir).string()] = sq::read_text_file(e.path().string());
  }
  return files;
}

struct CliResult {
  int status;
  std::string err;
};

CliResult run_cli(const std::string& args) {
  const std::string err_path = temp_dir("cli_stderr") + ".txt";
  const std::string cmd = std::string(SPACEQUANT_CLI_PATH) + " render " + args + " >/dev/null 2>" + err_path;
  const int rc = std::system(cmd.c_str());
  CliResult r{WIFEXITED(rc) ? WEXITSTATUS(rc) : -1, sq::file_exists(err_path) ? sq::read_text_file(err_path) : ""};
  fs::remove(err_path);
  return r;
}

// Fraction of model vertices whose projection has a spacecraft pixel (mask > 0, or
// image > threshold) within one pixel.
double fraction_on_spacecraft(const sq::Camera& cam, const sq::Pose& pose, const cv::Mat& m, int threshold) {
  const Eigen::Matrix3d R = pose.q.normalized().toRotationMatrix();
  int hit = 0, total = 0;
  for (const auto& p : sq::spacecraft_points()) {
    const Eigen::Vector2d uv = cam.project(R * p + pose.t);
    const int x = static_cast<int>(std::lround(uv.x())), y = static_cast<int>(std::lround(uv.y()));
    if (x < 0 || y < 0 || x >= cam.width || y >= cam.height) continue;  // outside the frame
    ++total;
    bool on = false;
    for (int dy = -1; dy <= 1; ++dy)
      for (int dx = -1; dx <= 1; ++dx) {
        const int xx = x + dx, yy = y + dy;
        if (xx >= 0 && yy >= 0 && xx < cam.width && yy < cam.height && m.at<uint8_t>(yy, xx) > threshold) on = true;
      }
    hit += on;
  }
  return total ? static_cast<double>(hit) / total : 0.0;
}

}  // namespace

TEST(SynthMesh, FewDozenFacesAroundTheOrigin) {
  const auto& m = sq::spacecraft_mesh();
  EXPECT_GE(m.faces.size(), 24u);
  EXPECT_LE(m.faces.size(), 120u);
  EXPECT_EQ(m.triangles.size(), m.triangle_face.size());
  EXPECT_GT(m.radius, 1.0);
  EXPECT_LT(m.radius, 2.0);
  for (const auto& f : m.faces) EXPECT_NEAR(f.normal.norm(), 1.0, 1e-9);
  EXPECT_EQ(sq::spacecraft_points().size(), m.vertices.size());
}

TEST(SynthRender, NoSymmetryRotationsLookAlike) {
  // Half and quarter turns about the body axes must change the image.
  const sq::Camera cam = sq::Camera::speed().resized(320, 200);
  sq::RenderScene s;
  s.pose.q = sq::quat_from_euler_zyx(0.3, 0.4, 0.5);
  s.pose.t = {0, 0, 6};
  s.sun = Eigen::Vector3d(0.3, -0.4, -1).normalized();
  cv::Mat mask0;
  const cv::Mat img0 = sq::render_image(cam, s, &mask0);
  const int area = cv::countNonZero(mask0);
  ASSERT_GT(area, 500);
  for (const auto& axis : {Eigen::Vector3d::UnitX(), Eigen::Vector3d::UnitY(), Eigen::Vector3d::UnitZ()}) {
    for (double angle : {M_PI, M_PI / 2}) {
      sq::RenderScene r = s;
      r.pose.q = s.pose.q * Eigen::Quaterniond(Eigen::AngleAxisd(angle, axis));
      const cv::Mat img = sq::render_image(cam, r);
      cv::Mat diff;
      cv::absdiff(img, img0, diff);
      const int changed = cv::countNonZero(diff > 10);
      EXPECT_GT(changed, area / 20) << "rotation of " << angle << " rad about body axis " << axis.transpose();
    }
  }
}

TEST(SynthRender, NearerPartHidesFartherOne) {
  // Nominal attitude: the camera sees the body's -z face head on, the longest mast
  // reaches from its corner towards the camera. Where the mast crosses the face, the
  // mast (nearer, lit at a grazing angle) must be drawn, not the bright face behind it.
  const sq::Camera cam = sq::Camera::speed().resized(320, 200);
  sq::RenderScene s;
  s.pose.t = {0, 0, 5};
  s.sun = {0, 0, -1};
  const cv::Mat img = sq::render_image(cam, s);
  const Eigen::Vector2d centre = cam.project(s.pose.t + Eigen::Vector3d(0.1, -0.1, -0.15));
  const double face = img.at<uint8_t>(std::lround(centre.y()), std::lround(centre.x()));
  EXPECT_GT(face, 100);
  const Eigen::Vector3d root(-0.32, 0.32, -0.14), dir = Eigen::Vector3d(-0.35, 0.35, -1).normalized();
  const Eigen::Vector3d on_mast = root + dir * 0.13;
  ASSERT_LT(std::abs(on_mast.x() / (5 + on_mast.z())), 0.4 / (5 - 0.15));  // inside the face's outline
  const Eigen::Vector2d m = cam.project(s.pose.t + on_mast);
  const double mast = img.at<uint8_t>(std::lround(m.y()), std::lround(m.x()));
  EXPECT_LT(mast, face - 30) << "mast at (" << m.transpose() << ")";
}

TEST(SynthRender, DeterministicAndMaskMatchesImage) {
  const sq::Camera cam = sq::Camera::speed().resized(160, 100);
  sq::RenderOptions o = small_options("");
  o.background_prob = 1.0;
  const sq::RenderScene s = sq::sample_scene(o, cam, sq::RenderSplit::Train, 3);
  EXPECT_TRUE(s.background);
  cv::Mat m1, m2;
  const cv::Mat a = sq::render_image(cam, s, &m1), b = sq::render_image(cam, s, &m2);
  ASSERT_EQ(a.type(), CV_8UC1);
  EXPECT_EQ(a.cols, 160);
  EXPECT_EQ(a.rows, 100);
  EXPECT_EQ(cv::countNonZero(a != b), 0);
  EXPECT_EQ(cv::countNonZero(m1 != m2), 0);
  // Background and noise do not change the mask.
  sq::RenderScene plain = s;
  plain.background = false;
  plain.noise_sigma = 0;
  cv::Mat m3;
  const cv::Mat c = sq::render_image(cam, plain, &m3);
  EXPECT_EQ(cv::countNonZero(m1 != m3), 0);
  EXPECT_GT(cv::countNonZero(a != c), 0);
  // Without background or noise, exactly the covered pixels are non-black (ambient > 0).
  EXPECT_EQ(cv::countNonZero((c > 0) != (m3 > 0)), 0);
  // Different images of a split differ.
  const sq::RenderScene s4 = sq::sample_scene(o, cam, sq::RenderSplit::Train, 4);
  const sq::RenderScene t3 = sq::sample_scene(o, cam, sq::RenderSplit::Test, 3);
  EXPECT_NE(s.pose.t, s4.pose.t);
  EXPECT_NE(s.pose.t, t3.pose.t);
}

TEST(SynthRender, ProjectedVerticesLandOnTheMask) {
  const sq::Camera cam = sq::Camera::speed().resized(160, 100);
  sq::RenderOptions o = small_options("");
  o.min_distance = 3;
  o.max_distance = 10;
  double sum = 0;
  const int n = 40;
  for (int i = 0; i < n; ++i) {
    sq::RenderScene s = sq::sample_scene(o, cam, sq::RenderSplit::Train, i);
    s.background = false;
    s.noise_sigma = 0;
    cv::Mat mask;
    sq::render_image(cam, s, &mask);
    const double f = fraction_on_spacecraft(cam, s.pose, mask, 0);
    EXPECT_GE(f, 0.8) << "image " << i;
    sum += f;
    // The spacecraft is small against the frame: the mask is not trivially everywhere.
    EXPECT_LT(cv::countNonZero(mask), cam.width * cam.height / 2) << "image " << i;
  }
  EXPECT_GE(sum / n, 0.95);
  // The check can fail: with the inverse rotation, vertices miss the rendered shape.
  double wrong = 0;
  for (int i = 0; i < n; ++i) {
    sq::RenderScene s = sq::sample_scene(o, cam, sq::RenderSplit::Train, i);
    cv::Mat mask;
    sq::render_image(cam, s, &mask);
    sq::Pose p = s.pose;
    p.q = p.q.conjugate();
    wrong += fraction_on_spacecraft(cam, p, mask, 0);
  }
  EXPECT_LT(wrong / n, 0.85);
}

TEST(SynthRender, SilhouetteMatchesAnIndependentPolygonFill) {
  // Reference: every face polygon projected with Camera::project and filled by OpenCV on
  // an 8x finer grid, averaged back to pixels. The union of all faces is the silhouette.
  // Area (5%) and centroid (0.2 px; 2x2 sampling of the thin masts) must agree: a half-pixel
  // convention error or a wrong pose convention fails this.
  const sq::Camera cam = sq::Camera::speed().resized(320, 200);
  const auto& mesh = sq::spacecraft_mesh();
  sq::RenderOptions o = small_options("");
  o.min_distance = 3;
  o.max_distance = 8;
  for (int i = 0; i < 10; ++i) {
    const sq::RenderScene s = sq::sample_scene(o, cam, sq::RenderSplit::Test, i);
    cv::Mat mask;
    sq::render_image(cam, s, &mask);
    constexpr int k = 8;
    cv::Mat1b fine = cv::Mat1b::zeros(cam.height * k, cam.width * k);
    const Eigen::Matrix3d R = s.pose.q.toRotationMatrix();
    for (const auto& tri : mesh.triangles) {
      std::vector<cv::Point> pts;
      for (int v : tri) {
        const Eigen::Vector2d uv = cam.project(R * mesh.vertices[v] + s.pose.t);
        // Fine pixel centres at integers, 4 fractional bits for fillConvexPoly.
        pts.emplace_back(std::lround(((uv.x() + 0.5) * k - 0.5) * 16), std::lround(((uv.y() + 0.5) * k - 0.5) * 16));
      }
      cv::fillConvexPoly(fine, pts, 255, cv::LINE_8, 4);
    }
    cv::Mat coarse;
    cv::resize(fine, coarse, mask.size(), 0, 0, cv::INTER_AREA);
    auto moments = [](const cv::Mat& m) { return cv::moments(m, false); };
    const cv::Moments a = moments(mask), b = moments(coarse);
    ASSERT_GT(b.m00, 0) << "image " << i;
    EXPECT_NEAR(a.m00 / b.m00, 1.0, 0.05) << "image " << i;
    EXPECT_NEAR(a.m10 / a.m00, b.m10 / b.m00, 0.2) << "image " << i;
    EXPECT_NEAR(a.m01 / a.m00, b.m01 / b.m00, 0.2) << "image " << i;
  }
}

TEST(RenderScene, LabelsInsideTheRequestedRanges) {
  const sq::Camera cam = sq::Camera::speed().resized(480, 300);
  sq::RenderOptions o = small_options("");
  o.min_distance = 4;
  o.max_distance = 12;
  o.orientation_spread_deg = 60;
  o.nominal = sq::quat_from_euler_zyx(0.2, -0.3, 0.1);
  double max_angle = 0, dmin = 1e9, dmax = 0;
  for (int i = 0; i < 2000; ++i) {
    const sq::RenderScene s = sq::sample_scene(o, cam, sq::RenderSplit::Train, i);
    EXPECT_NEAR(s.pose.q.norm(), 1.0, 1e-12);
    EXPECT_GE(s.pose.q.w(), 0.0);
    EXPECT_GT(s.pose.t.z(), 0.0);
    const double d = s.pose.t.norm();
    EXPECT_GE(d, 4.0 - 1e-9);
    EXPECT_LE(d, 12.0 + 1e-9);
    dmin = std::min(dmin, d);
    dmax = std::max(dmax, d);
    const double a = sq::quat_angle(s.pose.q, o.nominal) * 180 / M_PI;
    EXPECT_LE(a, 60.0 + 1e-6);
    max_angle = std::max(max_angle, a);
    const Eigen::Vector2d c = cam.project(s.pose.t);
    EXPECT_GE(c.x(), 0.05 * cam.width - 0.5);
    EXPECT_LE(c.x(), 0.95 * cam.width - 0.5);
    EXPECT_GE(c.y(), 0.05 * cam.height - 0.5);
    EXPECT_LE(c.y(), 0.95 * cam.height - 0.5);
    EXPECT_LE(s.sun.z(), 0.3 + 1e-12);
    EXPECT_NEAR(s.sun.norm(), 1.0, 1e-9);
  }
  EXPECT_GT(max_angle, 55.0);  // the spread is used, not collapsed
  EXPECT_LT(dmin, 4.1);
  EXPECT_GT(dmax, 11.9);
}

TEST(RenderScene, PoseDoesNotDependOnImageSize) {
  sq::RenderOptions o = small_options("");
  const sq::Camera small = sq::Camera::speed().resized(160, 100), full = sq::Camera::speed();
  for (int i = 0; i < 50; ++i) {
    const sq::RenderScene a = sq::sample_scene(o, small, sq::RenderSplit::Train, i);
    const sq::RenderScene b = sq::sample_scene(o, full, sq::RenderSplit::Train, i);
    EXPECT_LT((a.pose.q.coeffs() - b.pose.q.coeffs()).norm(), 1e-12);
    EXPECT_LT((a.pose.t - b.pose.t).norm(), 1e-9);
  }
}

TEST(RenderScene, FullSpreadIsUniformOnSO3) {
  // Under the Haar measure the rotation angle has mean pi/2 + 2/pi and P(angle < 90 deg)
  // = (pi/2 - 1)/pi.
  const sq::Camera cam = sq::Camera::speed().resized(160, 100);
  sq::RenderOptions o = small_options("");
  const int n = 20000;
  double mean = 0, below = 0;
  for (int i = 0; i < n; ++i) {
    const double a = sq::quat_angle(sq::sample_scene(o, cam, sq::RenderSplit::Test, i).pose.q,
                                    Eigen::Quaterniond::Identity());
    mean += a / n;
    below += (a < M_PI / 2) / static_cast<double>(n);
  }
  EXPECT_NEAR(mean, M_PI / 2 + 2 / M_PI, 0.02);
  EXPECT_NEAR(below, (M_PI / 2 - 1) / M_PI, 0.01);
}

TEST(SynthDataset, SameSeedSameBytesAnyThreads) {
  const std::string a = temp_dir("det_a"), b = temp_dir("det_b"), c = temp_dir("det_c");
  sq::RenderOptions o = small_options(a);
  o.background_prob = 0.5;
  o.threads = 1;
  sq::render_dataset(o);
  o.out_dir = b;
  o.threads = 2;
  sq::render_dataset(o);
  o.out_dir = c;
  o.seed = 8;
  sq::render_dataset(o);
  const auto ta = read_tree(a), tb = read_tree(b), tc = read_tree(c);
  ASSERT_EQ(ta.size(), 6u + 3u + 4u);  // images, train/test/camera/synth json
  EXPECT_TRUE(ta == tb) << "same seed, different threads: output differs";
  ASSERT_EQ(ta.size(), tc.size());
  for (const auto& [name, bytes] : ta) {
    if (name.find(".jpg") != std::string::npos || name == "train.json" || name == "test.json") {
      EXPECT_NE(bytes, tc.at(name)) << name << " is the same for seeds 7 and 8";
    }
  }
  for (const auto& d : {a, b, c}) fs::remove_all(d);
}

TEST(SynthDataset, WrittenLabelsAndCameraProjectOntoTheImages) {
  const std::string dir = temp_dir("labels");
  sq::RenderOptions o = small_options(dir);
  o.count = 12;
  o.test_count = 4;
  o.min_distance = 3;
  o.max_distance = 9;
  o.background_prob = 0;
  o.noise_sigma = 0;
  sq::render_dataset(o);
  const sq::Camera cam = sq::load_camera_json(sq::join_path(dir, "camera.json"));
  EXPECT_EQ(cam.width, 160);
  EXPECT_EQ(cam.height, 100);
  auto train = sq::read_label_file(sq::join_path(dir, "train.json"), sq::join_path(dir, "images/train"));
  auto test = sq::read_label_file(sq::join_path(dir, "test.json"), sq::join_path(dir, "images/test"));
  ASSERT_EQ(train.size(), 12u);
  ASSERT_EQ(test.size(), 4u);
  EXPECT_EQ(train.front().filename, "img000001.jpg");
  EXPECT_EQ(test.front().filename, "img000013.jpg");
  train.insert(train.end(), test.begin(), test.end());
  for (const auto& s : train) {
    ASSERT_TRUE(s.has_label) << s.filename;
    EXPECT_NEAR(s.pose.q.norm(), 1.0, 1e-9) << s.filename;
    EXPECT_GT(s.pose.t.z(), 0) << s.filename;
    EXPECT_GE(s.pose.t.norm(), 3.0 - 1e-9) << s.filename;
    EXPECT_LE(s.pose.t.norm(), 9.0 + 1e-9) << s.filename;
    const Eigen::Vector2d c = cam.project(s.pose.t);
    EXPECT_TRUE(c.x() >= 0 && c.y() >= 0 && c.x() < cam.width && c.y() < cam.height) << s.filename;

    const cv::Mat img = cv::imread(s.image_path, cv::IMREAD_UNCHANGED);
    ASSERT_FALSE(img.empty()) << s.image_path;
    ASSERT_EQ(img.channels(), 1);
    ASSERT_EQ(img.cols, 160);
    ASSERT_EQ(img.rows, 100);
    // Re-rendering the label pose with the written camera gives a mask the model hits.
    sq::RenderScene scene;
    scene.pose = s.pose;
    cv::Mat mask;
    sq::render_image(cam, scene, &mask);
    EXPECT_GE(fraction_on_spacecraft(cam, s.pose, mask, 0), 0.8) << s.filename;
    // In the JPEG itself: the model's vertices land on lit pixels, and every clearly
    // lit pixel lies within the label pose's projected model (bounding box + 2 px).
    EXPECT_GE(fraction_on_spacecraft(cam, s.pose, img, 6), 0.8) << s.filename;
    const Eigen::Matrix3d R = s.pose.q.toRotationMatrix();
    double umin = 1e9, umax = -1e9, vmin = 1e9, vmax = -1e9;
    for (const auto& p : sq::spacecraft_points()) {
      const Eigen::Vector2d uv = cam.project(R * p + s.pose.t);
      umin = std::min(umin, uv.x()), umax = std::max(umax, uv.x());
      vmin = std::min(vmin, uv.y()), vmax = std::max(vmax, uv.y());
    }
    int outside = 0;
    for (int y = 0; y < img.rows; ++y)
      for (int x = 0; x < img.cols; ++x)
        if (img.at<uint8_t>(y, x) > 24 && (x < umin - 2 || x > umax + 2 || y < vmin - 2 || y > vmax + 2)) ++outside;
    EXPECT_EQ(outside, 0) << s.filename;
  }
  fs::remove_all(dir);
}

TEST(SynthDataset, OpensAsASpeedDataset) {
  const std::string dir = temp_dir("open");
  sq::RenderOptions o = small_options(dir);
  o.test_count = -1;  // count / 10
  o.count = 20;
  sq::render_dataset(o);
  const sq::Dataset ds = sq::open_dataset(dir);
  EXPECT_EQ(ds.layout, sq::DatasetLayout::Speed);
  EXPECT_EQ(ds.train.size(), 20u);
  ASSERT_EQ(ds.test.size(), 2u);
  EXPECT_TRUE(ds.test[0].has_label);
  EXPECT_EQ(ds.camera.width, 160);
  EXPECT_EQ(ds.camera.height, 100);
  const sq::Camera want = sq::Camera::speed().resized(160, 100);
  EXPECT_DOUBLE_EQ(ds.camera.fx, want.fx);
  EXPECT_DOUBLE_EQ(ds.camera.cy, want.cy);
  for (const auto& s : ds.train) EXPECT_TRUE(sq::file_exists(s.image_path)) << s.image_path;
  fs::remove_all(dir);
}

TEST(SynthCli, WritesTheSpeedLayout) {
  const std::string dir = temp_dir("cli");
  const auto r = run_cli("--out " + dir + " --count 4 --test-count 2 --size 160x100 --seed 3 --threads 2");
  ASSERT_EQ(r.status, 0) << r.err;
  for (const char* f : {"train.json", "test.json", "camera.json", "images/train/img000001.jpg",
                        "images/train/img000004.jpg", "images/test/img000005.jpg", "images/test/img000006.jpg"}) {
    EXPECT_TRUE(sq::file_exists(sq::join_path(dir, f))) << f;
  }
  const auto cam = sq::read_json_file(sq::join_path(dir, "camera.json"));
  for (const char* k : {"Nu", "Nv", "fx", "fy", "ccx", "ccy", "cameraMatrix", "distCoeffs"}) EXPECT_TRUE(cam.contains(k)) << k;
  EXPECT_EQ(cam["Nu"], 160);
  EXPECT_EQ(cam["Nv"], 100);
  const auto train = sq::read_json_file(sq::join_path(dir, "train.json"));
  ASSERT_EQ(train.size(), 4u);
  EXPECT_TRUE(train[0].contains("q_vbs2tango"));
  EXPECT_TRUE(train[0].contains("r_Vo2To_vbs_true"));
  // No temporaries left behind.
  for (const auto& e : fs::recursive_directory_iterator(dir))
    EXPECT_EQ(e.path().string().find(".tmp."), std::string::npos) << e.path();

  // A non-empty directory is refused without --force and accepted with it.
  const auto again = run_cli("--out " + dir + " --count 2 --size 160x100");
  EXPECT_NE(again.status, 0);
  EXPECT_THAT(again.err, HasSubstr("--force"));
  const auto forced = run_cli("--out " + dir + " --count 2 --size 160x100 --force");
  EXPECT_EQ(forced.status, 0) << forced.err;
  EXPECT_EQ(sq::read_json_file(sq::join_path(dir, "train.json")).size(), 2u);
  fs::remove_all(dir);
}

TEST(SynthCli, BadValuesNameTheFlag) {
  const std::string dir = temp_dir("cli_bad");
  struct Case {
    std::string args, flag, value;
  };
  const Case cases[] = {
      {"--size 160by100", "--size", "160by100"},
      {"--size 0x100", "--size", "0x100"},
      {"--distance 5", "--distance", "5"},
      {"--distance 10,5", "--distance", "10,5"},
      {"--distance 0.5,5", "--distance", "0.5"},
      {"--orientation-spread 200", "--orientation-spread", "200"},
      {"--jpeg-quality 0", "--jpeg-quality", "0"},
      {"--count 0", "--count", "0"},
  };
  for (const auto& c : cases) {
    std::string args = "--out " + dir + " " + c.args;
    if (c.flag != "--count") args += " --count 2";
    if (c.flag != "--size") args += " --size 160x100";
    const auto r = run_cli(args);
    EXPECT_NE(r.status, 0) << c.args;
    EXPECT_THAT(r.err, HasSubstr(c.flag)) << c.args;
    EXPECT_THAT(r.err, HasSubstr(c.value)) << c.args;
  }
  EXPECT_FALSE(fs::exists(sq::join_path(dir, "train.json")));
  fs::remove_all(dir);
}
