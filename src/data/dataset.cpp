#include "data/dataset.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <random>
#include <limits>
#include <unordered_map>

#include "util/error.h"
#include "util/random.h"
#include "util/fs.h"

namespace fs = std::filesystem;

namespace sq {

namespace {

const char* const kQuatKeys[] = {"q_vbs2tango", "q_vbs2tango_true"};
const char* const kPosKey = "r_Vo2To_vbs_true";

bool is_dir(const std::string& p) {
  std::error_code ec;
  return fs::is_directory(p, ec);
}

// Reads `n` numbers stored under `key` of entry `e`; `where` names file and entry.
template <size_t N>
std::array<double, N> read_numbers(const nlohmann::json& e, const char* key, const std::string& where) {
  const auto& v = e.at(key);
  SQ_CHECK(v.is_array() && v.size() == N,
           where << ": key '" << key << "' must be an array of " << N << " numbers, got "
                 << (v.is_array() ? std::to_string(v.size()) + " elements" : std::string(v.type_name())));
  std::array<double, N> out{};
  for (size_t i = 0; i < N; ++i) {
    SQ_CHECK(v[i].is_number(), where << ": key '" << key << "' element " << i << " must be a number, got "
                                     << v[i].dump());
    out[i] = v[i].get<double>();
    SQ_CHECK(std::isfinite(out[i]), where << ": key '" << key << "' element " << i << " is not finite");
  }
  return out;
}

// Samples of a label file that may be absent (test.json, validation.json...).
std::vector<Sample> read_optional(const std::string& json_path, const std::string& images_dir) {
  if (!file_exists(json_path)) return {};
  return read_label_file(json_path, images_dir);
}

}  // namespace

std::vector<Sample> read_label_file(const std::string& json_path, const std::string& images_dir) {
  SQ_CHECK(file_exists(json_path), "label file '" << json_path << "' does not exist");
  const nlohmann::json j = read_json_file(json_path);  // names the file on malformed JSON
  SQ_CHECK(j.is_array(), json_path << ": a label file must be a JSON array of entries, got "
                                   << j.type_name());
  std::vector<Sample> out;
  out.reserve(j.size());
  std::unordered_map<std::string, size_t> seen;  // filename -> entry
  for (size_t i = 0; i < j.size(); ++i) {
    const auto& e = j[i];
    std::string where = json_path + ": entry " + std::to_string(i);
    SQ_CHECK(e.is_object(), where << " must be a JSON object, got " << e.type_name());
    SQ_CHECK(e.contains("filename"), where << ": key 'filename' is missing");
    SQ_CHECK(e["filename"].is_string() && !e["filename"].get<std::string>().empty(),
             where << ": key 'filename' must be a non-empty string");
    Sample s;
    s.filename = e["filename"].get<std::string>();
    where += " ('" + s.filename + "')";
    // A file name is a path inside the images folder: never absolute, never through "..".
    const fs::path name(s.filename);
    SQ_CHECK(name.is_relative() && std::none_of(name.begin(), name.end(), [](const fs::path& c) { return c == ".."; }),
             where << ": key 'filename' leaves the images folder '" << images_dir
                   << "' (allowed: a relative path without '..')");
    SQ_CHECK(seen.emplace(s.filename, i).second,
             where << ": key 'filename' repeats entry " << seen[s.filename] << "; every image is listed once");
    s.image_path = join_path(images_dir, s.filename);

    const char* qkey = nullptr;
    for (const char* k : kQuatKeys)
      if (e.contains(k)) qkey = k;
    const bool has_pos = e.contains(kPosKey);
    if (qkey || has_pos) {
      SQ_CHECK(qkey, where << ": key 'q_vbs2tango' (or 'q_vbs2tango_true') is missing while '" << kPosKey
                           << "' is present");
      SQ_CHECK(has_pos, where << ": key '" << kPosKey << "' is missing while '" << qkey << "' is present");
      const auto q = read_numbers<4>(e, qkey, where);
      const auto r = read_numbers<3>(e, kPosKey, where);
      Eigen::Quaterniond quat = quat_from_wxyz(q);
      SQ_CHECK(quat.norm() > 1e-6, where << ": key '" << qkey << "' is a zero quaternion");
      // Labels are unit quaternions to float precision; anything further off is not a
      // rotation someone wrote down (e.g. a swapped field), so it is refused, not normalized.
      SQ_CHECK(std::abs(quat.norm() - 1) <= 1e-3,
               where << ": key '" << qkey << "' has norm " << quat.norm() << ", not a unit quaternion (allowed: |q| = 1 +- 1e-3)");
      SQ_CHECK(r[2] > 0, where << ": key '" << kPosKey << "' has z = " << r[2]
                               << ": the target must lie in front of the camera (z > 0)");
      s.pose.q = quat.normalized();
      s.pose.t = Eigen::Vector3d(r[0], r[1], r[2]);
      s.has_label = true;
    }
    out.push_back(std::move(s));
  }
  return out;
}

void write_label_file(const std::string& json_path, const std::vector<Sample>& samples) {
  nlohmann::json j = nlohmann::json::array();
  for (const auto& s : samples) {
    nlohmann::json e = {{"filename", s.filename}};
    if (s.has_label) {
      const auto q = quat_to_wxyz(s.pose.q);
      e["q_vbs2tango"] = {q[0], q[1], q[2], q[3]};
      e["r_Vo2To_vbs_true"] = {s.pose.t.x(), s.pose.t.y(), s.pose.t.z()};
    }
    j.push_back(std::move(e));
  }
  write_json_atomic(json_path, j);
}

Dataset open_dataset(const std::string& spec) {
  SQ_CHECK(!spec.empty(), "dataset path is empty (expected ROOT or ROOT:DOMAIN)");
  Dataset ds;
  ds.root = spec;
  // "ROOT:DOMAIN": the part after the last ':' is a domain when it is a plain name and
  // the whole string is not itself an existing directory.
  const auto colon = spec.rfind(':');
  if (colon != std::string::npos && colon > 0 && spec.find('/', colon) == std::string::npos &&
      !is_dir(spec)) {
    ds.root = spec.substr(0, colon);
    ds.domain = spec.substr(colon + 1);
    SQ_CHECK(!ds.domain.empty(), "dataset '" << spec << "': empty domain after ':'");
  }
  SQ_CHECK(is_dir(ds.root), "dataset root '" << ds.root << "' is not a directory");

  const std::string camera_json = join_path(ds.root, "camera.json");
  ds.camera = file_exists(camera_json) ? load_camera_json(camera_json) : Camera::speed();

  if (ds.domain.empty() && file_exists(join_path(ds.root, "train.json"))) {
    ds.layout = DatasetLayout::Speed;
    const std::string images = join_path(ds.root, "images");
    ds.train = read_label_file(join_path(ds.root, "train.json"), join_path(images, "train"));
    ds.test = read_optional(join_path(ds.root, "test.json"), join_path(images, "test"));
    ds.real_test = read_optional(join_path(ds.root, "real_test.json"), join_path(images, "real_test"));
    return ds;
  }
  if (ds.domain.empty()) {
    SQ_CHECK(is_dir(join_path(ds.root, "synthetic")),
             "dataset '" << ds.root << "' is neither SPEED (no '" << join_path(ds.root, "train.json")
                         << "') nor SPEED+ (no domain given and no '" << join_path(ds.root, "synthetic")
                         << "' folder; use ROOT:DOMAIN)");
    ds.domain = "synthetic";
  }
  ds.layout = DatasetLayout::SpeedPlus;
  const std::string dom = join_path(ds.root, ds.domain);
  SQ_CHECK(is_dir(dom), "dataset '" << spec << "': SPEED+ domain folder '" << dom << "' does not exist");
  const std::string images = join_path(dom, "images");
  ds.train = read_optional(join_path(dom, "train.json"), images);
  ds.validation = read_optional(join_path(dom, "validation.json"), images);
  ds.test = read_optional(join_path(dom, "test.json"), images);
  SQ_CHECK(!ds.train.empty() || !ds.validation.empty() || !ds.test.empty(),
           "dataset '" << spec << "': SPEED+ domain '" << dom
                       << "' has no train.json, validation.json or test.json with entries");
  return ds;
}

Split make_split(const Dataset& ds, uint64_t seed, double train_fraction) {
  Split s;
  s.seed = seed;
  if (!ds.validation.empty()) {
    s.method = "validation-file";
    s.train = ds.train;
    s.val = ds.validation;
    return s;
  }
  SQ_CHECK(train_fraction > 0.0 && train_fraction <= 1.0,
           "split train fraction " << train_fraction << " is outside (0, 1]");
  s.method = "seeded";
  const size_t n = ds.train.size();
  std::vector<size_t> idx(n);
  for (size_t i = 0; i < n; ++i) idx[i] = i;
  std::mt19937_64 rng(seed);
  shuffle_in_place(idx, rng);

  size_t n_train = static_cast<size_t>(std::llround(train_fraction * static_cast<double>(n)));
  if (train_fraction < 1.0 && n >= 2) n_train = std::clamp<size_t>(n_train, 1, n - 1);
  n_train = std::min(n_train, n);
  // Each list keeps the order of train.json, so split.json reads like the label file.
  std::vector<size_t> tr(idx.begin(), idx.begin() + n_train), va(idx.begin() + n_train, idx.end());
  std::sort(tr.begin(), tr.end());
  std::sort(va.begin(), va.end());
  for (size_t i : tr) s.train.push_back(ds.train[i]);
  for (size_t i : va) s.val.push_back(ds.train[i]);
  return s;
}

nlohmann::json split_to_json(const Split& s) {
  nlohmann::json tr = nlohmann::json::array(), va = nlohmann::json::array();
  for (const auto& x : s.train) tr.push_back(x.filename);
  for (const auto& x : s.val) va.push_back(x.filename);
  return {{"method", s.method}, {"seed", s.seed}, {"train", tr}, {"val", va}};
}

Split split_from_json(const nlohmann::json& j, const Dataset& ds, const std::string& where) {
  SQ_CHECK(j.is_object(), where << ": split must be a JSON object");
  for (const char* k : {"method", "seed", "train", "val"})
    SQ_CHECK(j.contains(k), where << ": split key '" << k << "' is missing (need method, seed, train, val)");
  SQ_CHECK(j["method"].is_string(), where << ": split key 'method' must be a string");
  SQ_CHECK(j["seed"].is_number_integer(), where << ": split key 'seed' must be an integer");
  Split s;
  s.method = j["method"].get<std::string>();
  s.seed = j["seed"].get<uint64_t>();

  std::unordered_map<std::string, const Sample*> in_train, in_val;
  for (const auto& x : ds.train) in_train.emplace(x.filename, &x);
  for (const auto& x : ds.validation) in_val.emplace(x.filename, &x);
  auto fill = [&](const char* key, std::vector<Sample>& out, const auto& first, const auto& second) {
    SQ_CHECK(j[key].is_array(), where << ": split key '" << key << "' must be an array of filenames");
    for (size_t i = 0; i < j[key].size(); ++i) {
      const auto& f = j[key][i];
      SQ_CHECK(f.is_string(), where << ": split '" << key << "' entry " << i << " must be a filename string");
      const std::string name = f.get<std::string>();
      const Sample* found = nullptr;
      if (auto it = first.find(name); it != first.end()) found = it->second;
      else if (auto it2 = second.find(name); it2 != second.end()) found = it2->second;
      SQ_CHECK(found, where << ": split '" << key << "' entry " << i << " ('" << name
                                         << "') is not in the dataset '" << ds.root << "'");
      out.push_back(*found);
    }
  };
  fill("train", s.train, in_train, in_val);
  fill("val", s.val, in_val, in_train);
  return s;
}

}  // namespace sq
