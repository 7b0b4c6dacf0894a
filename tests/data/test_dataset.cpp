#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <functional>
#include <set>

#include "support/doc_examples.h"
#include "support/test_support.h"
#include "data/camera.h"
#include "data/dataset.h"
#include "data_test_util.h"
#include "util/error.h"

using ::testing::HasSubstr;
using sqtest::TempDir;

namespace {

nlohmann::json entry(const std::string& name) {
  return {{"filename", name}, {"q_vbs2tango", {1, 0, 0, 0}}, {"r_Vo2To_vbs_true", {0, 0, 10}}};
}

sq::Dataset dataset_with_train(int n) {
  sq::Dataset ds;
  for (int i = 0; i < n; ++i) {
    sq::Sample s;
    s.filename = "img" + std::to_string(i) + ".jpg";
    s.has_label = true;
    ds.train.push_back(s);
  }
  return ds;
}

}  // namespace

TEST(Dataset, SpeedLayoutDetected) {
  TempDir dir("speed");
  const auto written = sqtest::write_speed_dataset(dir.path(), 5, 2);
  const sq::Dataset ds = sq::open_dataset(dir.path());
  EXPECT_EQ(ds.layout, sq::DatasetLayout::Speed);
  EXPECT_EQ(ds.domain, "");
  ASSERT_EQ(ds.train.size(), 5u);
  ASSERT_EQ(ds.test.size(), 2u);
  EXPECT_TRUE(ds.validation.empty());
  EXPECT_EQ(ds.train[3].filename, "img000004.png");
  EXPECT_EQ(ds.train[3].image_path, dir / "images/train/img000004.png");
  EXPECT_TRUE(sq::file_exists(ds.train[3].image_path));
  EXPECT_TRUE(ds.train[3].has_label);
  EXPECT_LT(sq::quat_angle(ds.train[3].pose.q, written[3].pose.q), 1e-7);
  EXPECT_LT((ds.train[3].pose.t - written[3].pose.t).norm(), 1e-12);
  EXPECT_FALSE(ds.test[0].has_label);
  EXPECT_EQ(ds.test[1].image_path, dir / "images/test/img000007.png");
  EXPECT_DOUBLE_EQ(ds.camera.fx, sq::Camera::speed().fx);
  EXPECT_TRUE(ds.real_test.empty());  // optional
}

TEST(Dataset, SpeedRealTestIsReadWhenPresent) {
  TempDir dir("speed_real");
  sqtest::write_speed_dataset(dir.path(), 3, 0);
  sqtest::write_json(dir / "real_test.json", nlohmann::json::array({{{"filename", "img000100real.jpg"}}}));
  const sq::Dataset ds = sq::open_dataset(dir.path());
  ASSERT_EQ(ds.real_test.size(), 1u);
  EXPECT_EQ(ds.real_test[0].image_path, dir / "images/real_test/img000100real.jpg");
  EXPECT_FALSE(ds.real_test[0].has_label);
}

TEST(Dataset, CameraJsonOverridesSpeedCamera) {
  TempDir dir("speedcam");
  sqtest::write_speed_dataset(dir.path(), 2, 0);
  sq::Camera c = sq::Camera::speed().resized(640, 400);
  sqtest::write_json(dir / "camera.json", sq::camera_to_json(c));
  const sq::Dataset ds = sq::open_dataset(dir.path());
  EXPECT_EQ(ds.camera.width, 640);
  EXPECT_DOUBLE_EQ(ds.camera.fx, c.fx);
  EXPECT_DOUBLE_EQ(ds.camera.cy, c.cy);
}

TEST(Dataset, SpeedPlusLayoutDetectedWithAndWithoutDomain) {
  TempDir dir("speedplus");
  sqtest::write_json(dir / "camera.json", {{"Nu", 1920}, {"Nv", 1200}, {"fx", 2988.58}, {"fy", 2988.34},
                                           {"ccx", 960}, {"ccy", 600},
                                           {"cameraMatrix", {{2988.58, 0, 960}, {0, 2988.34, 600}, {0, 0, 1}}},
                                           {"distCoeffs", {-0.22, 0.51, -0.0007, 0.0002, -0.94}}});
  nlohmann::json train = nlohmann::json::array(), val = nlohmann::json::array();
  for (int i = 0; i < 4; ++i)
    train.push_back({{"filename", "img" + std::to_string(i) + ".jpg"},
                     {"q_vbs2tango_true", {0, 1, 0, 0}},
                     {"r_Vo2To_vbs_true", {0.1, 0.2, 7.0 + i}}});
  val.push_back({{"filename", "img9.jpg"}, {"q_vbs2tango_true", {0, 0, 1, 0}}, {"r_Vo2To_vbs_true", {0, 0, 9}}});
  sqtest::write_json(dir / "synthetic/train.json", train);
  sqtest::write_json(dir / "synthetic/validation.json", val);
  sqtest::write_json(dir / "lightbox/test.json", nlohmann::json::array({{{"filename", "img000001.jpg"}}}));

  const sq::Dataset ds = sq::open_dataset(dir.path());
  EXPECT_EQ(ds.layout, sq::DatasetLayout::SpeedPlus);
  EXPECT_EQ(ds.domain, "synthetic");
  ASSERT_EQ(ds.train.size(), 4u);
  ASSERT_EQ(ds.validation.size(), 1u);
  EXPECT_EQ(ds.train[2].image_path, dir / "synthetic/images/img2.jpg");
  EXPECT_NEAR(ds.train[2].pose.q.x(), 1.0, 1e-12);
  EXPECT_DOUBLE_EQ(ds.train[2].pose.t.z(), 9.0);
  EXPECT_DOUBLE_EQ(ds.camera.fx, 2988.58);
  EXPECT_EQ(ds.camera.dist.size(), 5u);

  const sq::Split split = sq::make_split(ds);
  EXPECT_EQ(split.method, "validation-file");
  EXPECT_EQ(split.train.size(), 4u);
  ASSERT_EQ(split.val.size(), 1u);
  EXPECT_EQ(split.val[0].filename, "img9.jpg");

  const sq::Dataset lb = sq::open_dataset(dir.path() + ":lightbox");
  EXPECT_EQ(lb.layout, sq::DatasetLayout::SpeedPlus);
  EXPECT_EQ(lb.domain, "lightbox");
  EXPECT_EQ(lb.root, dir.path());
  EXPECT_TRUE(lb.train.empty());
  ASSERT_EQ(lb.test.size(), 1u);
  EXPECT_FALSE(lb.test[0].has_label);
  EXPECT_EQ(lb.test[0].image_path, dir / "lightbox/images/img000001.jpg");

  EXPECT_THAT(sq::test::error_of([&] { sq::open_dataset(dir.path() + ":sunlamp"); }), HasSubstr("sunlamp"));
}

TEST(Dataset, MissingTrainJsonIsAnErrorNamingIt) {
  TempDir dir("empty");
  const std::string msg = sq::test::error_of([&] { sq::open_dataset(dir.path()); });
  EXPECT_THAT(msg, HasSubstr(dir / "train.json"));
  EXPECT_THAT(sq::test::error_of([&] { sq::open_dataset(dir / "nonexistent"); }), HasSubstr("nonexistent"));
  EXPECT_THAT(sq::test::error_of([&] { sq::read_label_file(dir / "train.json", dir.path()); }),
              HasSubstr(dir / "train.json"));
}

TEST(Dataset, MalformedJsonNamesFile) {
  TempDir dir("malformed");
  sq::write_file_atomic(dir / "train.json", "[{\"filename\": \"a.jpg\",");
  const std::string msg = sq::test::error_of([&] { sq::open_dataset(dir.path()); });
  EXPECT_THAT(msg, HasSubstr(dir / "train.json"));
  EXPECT_THAT(msg, HasSubstr("malformed JSON"));
  sq::write_file_atomic(dir / "train.json", "{\"filename\": \"a.jpg\"}");
  EXPECT_THAT(sq::test::error_of([&] { sq::open_dataset(dir.path()); }), HasSubstr("JSON array"));
}

TEST(Dataset, BadEntriesNameFileEntryAndKey) {
  TempDir dir("badentry");
  const std::string path = dir / "train.json";
  auto write_with = [&](const nlohmann::json& bad) {
    sqtest::write_json(path, nlohmann::json::array({entry("a.jpg"), entry("b.jpg"), bad}));
  };
  auto check = [&](const std::vector<std::string>& parts) {
    const std::string msg = sq::test::error_of([&] { sq::read_label_file(path, dir.path()); });
    EXPECT_THAT(msg, HasSubstr(path));
    for (const auto& p : parts) EXPECT_THAT(msg, HasSubstr(p));
  };

  nlohmann::json e = entry("c.jpg");
  e["q_vbs2tango"] = {1, 0, 0};
  write_with(e);
  check({"entry 2", "c.jpg", "q_vbs2tango", "4 numbers", "3 elements"});

  e = entry("c.jpg");
  e["q_vbs2tango"] = {1, 0, "x", 0};
  write_with(e);
  check({"entry 2", "q_vbs2tango", "element 2"});

  e = entry("c.jpg");
  e["r_Vo2To_vbs_true"] = {1, 2, 3, 4};
  write_with(e);
  check({"entry 2", "c.jpg", "r_Vo2To_vbs_true", "3 numbers"});

  e = entry("c.jpg");
  e.erase("r_Vo2To_vbs_true");
  write_with(e);
  check({"entry 2", "c.jpg", "r_Vo2To_vbs_true", "missing"});

  e = entry("c.jpg");
  e.erase("q_vbs2tango");
  write_with(e);
  check({"entry 2", "c.jpg", "q_vbs2tango", "missing"});

  e = entry("c.jpg");
  e.erase("filename");
  write_with(e);
  check({"entry 2", "filename", "missing"});

  e = entry("c.jpg");
  e["q_vbs2tango"] = {0, 0, 0, 0};
  write_with(e);
  check({"entry 2", "zero quaternion"});
}

TEST(Dataset, UnlabeledEntriesAreAllowed) {
  TempDir dir("unlabeled");
  sqtest::write_json(dir / "test.json", nlohmann::json::array({{{"filename", "x.jpg"}}, entry("y.jpg")}));
  const auto s = sq::read_label_file(dir / "test.json", dir / "images");
  ASSERT_EQ(s.size(), 2u);
  EXPECT_FALSE(s[0].has_label);
  EXPECT_TRUE(s[1].has_label);
  EXPECT_EQ(s[0].image_path, dir / "images/x.jpg");
}

TEST(Dataset, WriteLabelFileIsSpeedFormatAndRoundTrips) {
  TempDir dir("roundtrip");
  std::vector<sq::Sample> in;
  for (int i = 0; i < 3; ++i) {
    sq::Sample s;
    s.filename = "img" + std::to_string(i) + ".jpg";
    s.pose = sqtest::test_pose(i);
    s.has_label = i != 2;
    in.push_back(s);
  }
  sq::write_label_file(dir / "labels.json", in);
  const nlohmann::json j = sq::read_json_file(dir / "labels.json");
  ASSERT_EQ(j.size(), 3u);
  EXPECT_EQ(j[0]["filename"], "img0.jpg");
  ASSERT_TRUE(j[0].contains("q_vbs2tango"));
  ASSERT_TRUE(j[0].contains("r_Vo2To_vbs_true"));
  EXPECT_DOUBLE_EQ(j[1]["q_vbs2tango"][0].get<double>(), in[1].pose.q.w());
  EXPECT_DOUBLE_EQ(j[1]["r_Vo2To_vbs_true"][2].get<double>(), in[1].pose.t.z());
  EXPECT_FALSE(j[2].contains("q_vbs2tango"));

  const auto out = sq::read_label_file(dir / "labels.json", "imgs");
  ASSERT_EQ(out.size(), 3u);
  for (int i = 0; i < 2; ++i) {
    EXPECT_TRUE(out[i].has_label);
    EXPECT_LT(sq::quat_angle(out[i].pose.q, in[i].pose.q), 1e-7);
    EXPECT_EQ(out[i].pose.t, in[i].pose.t);  // doubles are written with round-trip precision
  }
  EXPECT_FALSE(out[2].has_label);
  for (const auto& e : sqtest::fs::directory_iterator(dir.path()))
    EXPECT_EQ(e.path().filename(), "labels.json");  // no temporary left behind
}

TEST(Split, SeededIsDeterministicDisjointAnd85To15) {
  const sq::Dataset ds = dataset_with_train(200);
  const sq::Split a = sq::make_split(ds), b = sq::make_split(ds, 1001);
  EXPECT_EQ(a.method, "seeded");
  EXPECT_EQ(a.seed, 1001u);
  ASSERT_EQ(a.train.size(), 170u);
  ASSERT_EQ(a.val.size(), 30u);
  std::set<std::string> tr, va;
  for (size_t i = 0; i < a.train.size(); ++i) {
    EXPECT_EQ(a.train[i].filename, b.train[i].filename);
    tr.insert(a.train[i].filename);
  }
  for (size_t i = 0; i < a.val.size(); ++i) {
    EXPECT_EQ(a.val[i].filename, b.val[i].filename);
    va.insert(a.val[i].filename);
  }
  EXPECT_EQ(tr.size(), 170u);
  EXPECT_EQ(va.size(), 30u);
  for (const auto& f : va) EXPECT_EQ(tr.count(f), 0u) << f;

  const sq::Split c = sq::make_split(ds, 7);
  std::set<std::string> vc;
  for (const auto& s : c.val) vc.insert(s.filename);
  EXPECT_NE(vc, va);
  // 85/15 of an odd count, and a tiny set still gets one validation sample.
  EXPECT_EQ(sq::make_split(dataset_with_train(7)).val.size(), 1u);
  EXPECT_EQ(sq::make_split(dataset_with_train(2)).val.size(), 1u);
}

TEST(Split, SeededSplitIsPinnedAcrossMachines) {
  // The split depends only on std::mt19937_64 (fixed by the standard) and our own
  // Fisher-Yates, so these values hold on every platform and standard library.
  const sq::Split s = sq::make_split(dataset_with_train(20));
  ASSERT_EQ(s.val.size(), 3u);
  std::vector<std::string> val;
  for (const auto& x : s.val) val.push_back(x.filename);
  EXPECT_THAT(val, ::testing::ElementsAre("img5.jpg", "img8.jpg", "img9.jpg"));
}

TEST(Split, JsonRoundTripAndUnknownFilename) {
  const sq::Dataset ds = dataset_with_train(20);
  const sq::Split a = sq::make_split(ds, 5);
  const nlohmann::json j = sq::split_to_json(a);
  EXPECT_EQ(j["method"], "seeded");
  EXPECT_EQ(j["seed"], 5);
  EXPECT_EQ(j["train"].size(), a.train.size());
  const sq::Split b = sq::split_from_json(j, ds, "run/split.json");
  ASSERT_EQ(b.val.size(), a.val.size());
  for (size_t i = 0; i < a.val.size(); ++i) EXPECT_EQ(b.val[i].filename, a.val[i].filename);
  EXPECT_EQ(b.method, a.method);
  EXPECT_EQ(b.seed, 5u);

  nlohmann::json bad = j;
  bad["val"].push_back("nope.jpg");
  const std::string msg = sq::test::error_of([&] { sq::split_from_json(bad, ds, "run/split.json"); });
  EXPECT_THAT(msg, HasSubstr("run/split.json"));
  EXPECT_THAT(msg, HasSubstr("nope.jpg"));
  bad = j;
  bad.erase("train");
  EXPECT_THAT(sq::test::error_of([&] { sq::split_from_json(bad, ds, "run/split.json"); }), HasSubstr("'train'"));
}

// The examples of docs/data.md, read by the real readers.
TEST(Dataset, TheDocumentedExamplesRead) {
  const auto labels = sq::read_label_file(sq::test::doc_example("data.md", "train.json"), "/images");
  ASSERT_EQ(labels.size(), 2u);
  EXPECT_EQ(labels[0].filename, "img000001.jpg");
  EXPECT_EQ(labels[0].image_path, "/images/img000001.jpg");
  EXPECT_TRUE(labels[0].has_label);
  EXPECT_DOUBLE_EQ(labels[0].pose.q.w(), 0.5);
  EXPECT_DOUBLE_EQ(labels[0].pose.q.x(), -0.5);
  EXPECT_DOUBLE_EQ(labels[1].pose.t.z(), 11.5);
  const sq::Camera c = sq::load_camera_json(sq::test::doc_example("data.md", "camera.json"));
  const sq::Camera speed = sq::Camera::speed();
  EXPECT_EQ(c.width, 1920);
  EXPECT_EQ(c.height, 1200);
  EXPECT_NEAR(c.fx, speed.fx, 0.01);  // the documented camera is SPEED's
  EXPECT_DOUBLE_EQ(c.cx, 960);
  EXPECT_EQ(c.dist.size(), 5u);
}
