// The bad-input corpus: one table per command, every row a broken input through the
// real CLI. Each must exit non-zero with a message naming the file, key or value, and
// leave what an earlier run wrote (the row's `keep` path) byte for byte as it was.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/mount.h>

#include <opencv2/imgcodecs.hpp>

#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "support/test_support.h"
#include "support/tiny_dataset.h"
#include "util/checksum.h"
#include "util/fs.h"

namespace fs = std::filesystem;
using nlohmann::json;
using sq::test::run_cli;

namespace {

const char* const kModel = " --image-size 48x64 --width-mult 0.25 --ori-bins 4 --batch 8 --threads 1 --workers 0";

std::string base_dir() {
  static const std::string d = [] {
    const std::string p = (fs::temp_directory_path() / ("sq_bad_inputs_" + std::to_string(::getpid()))).string();
    fs::remove_all(p);
    fs::create_directories(p);
    return p;
  }();
  return d;
}

std::string must_run(const std::string& args) {
  const auto r = run_cli(args);
  EXPECT_EQ(r.rc, 0) << args << "\n" << r.output;
  return r.output;
}

// What the rows start from: a dataset, a Float32 and a w4a4 checkpoint, an export with
// its integer graph and HLS project, a sweep's results.jsonl, a study's study.json.
struct Fixture {
  std::string data, float_ckpt, quant_ckpt, export_dir, results, study_json;
};

const Fixture& fixture() {
  static const Fixture f = [] {
    Fixture f;
    const std::string b = base_dir();
    f.data = sq::test::tiny_dataset();
    must_run("train --data " + f.data + " --out " + b + "/float --epochs 1 --no-augment" + kModel);
    f.float_ckpt = b + "/float/last.pt";
    must_run("train --data " + f.data + " --out " + b + "/w4a4 --epochs 1 --no-augment --bits w4a4 --init " +
             f.float_ckpt + kModel);
    f.quant_ckpt = b + "/w4a4/last.pt";
    f.export_dir = b + "/export";
    must_run("export --checkpoint " + f.quant_ckpt + " --out " + f.export_dir + " --format int,hls --target-fps 10");
    f.results = std::string(SPACEQUANT_SOURCE_DIR) + "/fuzz/corpus/results_jsonl/results.jsonl";
    f.study_json = std::string(SPACEQUANT_SOURCE_DIR) + "/fuzz/corpus/study_json/study.json";
    return f;
  }();
  return f;
}

// Every file under `path` (or the file itself) with its checksum; "" when absent.
std::string snapshot(const std::string& path) {
  if (path.empty() || !fs::exists(path)) return "";
  std::ostringstream os;
  if (fs::is_regular_file(path)) return sq::fnv1a_hex(sq::read_text_file(path));
  std::map<std::string, std::string> files;
  for (const auto& e : fs::recursive_directory_iterator(path))
    files[fs::relative(e.path(), path).string()] = e.is_regular_file() ? sq::fnv1a_hex(sq::read_text_file(e.path().string())) : "dir";
  for (const auto& [k, v] : files) os << k << " " << v << "\n";
  return os.str();
}

std::string copy_dataset(const std::string& dir) {
  const std::string d = dir + "/data";
  fs::copy(fixture().data, d, fs::copy_options::recursive);
  return d;
}

void edit_json(const std::string& path, const std::function<void(json&)>& edit) {
  json j = sq::read_json_file(path);
  edit(j);
  sq::write_json_atomic(path, j);
}

void write(const std::string& path, const std::string& text) {
  std::ofstream(path, std::ios::binary | std::ios::trunc) << text;
}

void truncate_half(const std::string& path) {
  const std::string s = sq::read_text_file(path);
  write(path, s.substr(0, s.size() / 2));
}

void flip_byte(const std::string& path, double where) {
  std::string s = sq::read_text_file(path);
  s[static_cast<size_t>(where * (s.size() - 1))] ^= 0x5a;
  write(path, s);
}

// A run directory an earlier job left: train --force into it must not touch it when an
// input is bad.
std::string earlier_run(const std::string& dir) {
  const std::string run = dir + "/run";
  fs::create_directories(run);
  write(run + "/config.json", "{\"earlier\": true}\n");
  write(run + "/metrics.jsonl", "{\"epoch\": 1}\n");
  return run;
}

std::string train_into(const std::string& data, const std::string& run, const std::string& extra = "") {
  return "train --data " + data + " --out " + run + " --force --epochs 1" + kModel + extra;
}

// A label file edit on a copy of the dataset, run through train.
struct LabelRow {
  std::string name;
  std::function<void(json&)> edit;
  std::vector<std::string> expect;
};

struct Row {
  std::string name;
  // Builds the bad input under `dir`; returns the CLI arguments and sets `keep`.
  std::function<std::string(const std::string& dir, std::string& keep)> make;
  std::vector<std::string> expect;
  bool needs_mount = false;
};

Row label_row(const LabelRow& l) {
  return {"labels: " + l.name,
          [l](const std::string& dir, std::string& keep) {
            const std::string data = copy_dataset(dir);
            edit_json(data + "/train.json", l.edit);
            keep = earlier_run(dir);
            return train_into(data, keep);
          },
          [&] {
            auto e = l.expect;
            e.push_back("train.json");
            return e;
          }()};
}

json& entry(json& j, int i) { return j[i]; }

// A tmpfs at dir/mnt, read-only or with `free_bytes` left; false where mounting is not
// permitted (the row is then skipped and counted as such).
bool mount_tmpfs(const std::string& mnt, bool read_only, const std::string& earlier_file) {
  fs::create_directories(mnt);
  if (::mount("tmpfs", mnt.c_str(), "tmpfs", 0, "size=64k") != 0) return false;
  write(mnt + "/" + earlier_file, "earlier output\n");
  if (read_only) return ::mount("tmpfs", mnt.c_str(), "tmpfs", MS_REMOUNT | MS_RDONLY, "size=64k") == 0;
  std::ofstream fill(mnt + "/fill", std::ios::binary);
  const std::string block(4096, '\0');
  for (int i = 0; i < 64 && fill.write(block.data(), block.size()); ++i) fill.flush();
  return true;
}

std::vector<Row> corpus() {
  const Fixture& f = fixture();
  std::vector<Row> rows;
  // --- train: labels (SPEED train.json) ---
  for (const LabelRow& l : std::vector<LabelRow>{
           {"not an array", [](json& j) { j = json::object(); }, {"JSON array"}},
           {"entry not an object", [](json& j) { entry(j, 3) = 5; }, {"entry 3", "JSON object"}},
           {"filename missing", [](json& j) { entry(j, 2).erase("filename"); }, {"entry 2", "'filename'"}},
           {"filename a number", [](json& j) { entry(j, 2)["filename"] = 7; }, {"entry 2", "'filename'"}},
           {"quaternion of 3", [](json& j) { entry(j, 1)["q_vbs2tango"] = {1, 0, 0}; }, {"entry 1", "q_vbs2tango", "4 numbers"}},
           {"quaternion a string", [](json& j) { entry(j, 1)["q_vbs2tango"] = "1 0 0 0"; }, {"entry 1", "q_vbs2tango"}},
           {"quaternion element null", [](json& j) { entry(j, 1)["q_vbs2tango"][2] = nullptr; }, {"entry 1", "element 2"}},
           {"zero quaternion", [](json& j) { entry(j, 4)["q_vbs2tango"] = {0, 0, 0, 0}; }, {"entry 4", "zero quaternion"}},
           {"non-unit quaternion", [](json& j) { entry(j, 4)["q_vbs2tango"] = {2, 0, 0, 0}; }, {"entry 4", "norm 2", "unit quaternion"}},
           {"position behind the camera", [](json& j) { entry(j, 5)["r_Vo2To_vbs_true"][2] = -3.0; }, {"entry 5", "z = -3", "in front of the camera"}},
           {"position without quaternion", [](json& j) { entry(j, 6).erase("q_vbs2tango"); }, {"entry 6", "'q_vbs2tango'", "missing"}},
           {"duplicate filename", [](json& j) { entry(j, 7)["filename"] = entry(j, 2)["filename"]; }, {"entry 7", "repeats entry 2"}},
           {"filename leaves the root", [](json& j) { entry(j, 8)["filename"] = "../../train.json"; }, {"entry 8", "../../train.json", "leaves the images folder"}},
           {"absolute filename", [](json& j) { entry(j, 8)["filename"] = "/etc/passwd"; }, {"entry 8", "/etc/passwd", "leaves the images folder"}},
       })
    rows.push_back(label_row(l));
  rows.push_back({"labels: a number beyond double", [](const std::string& dir, std::string& keep) {
                    const std::string data = copy_dataset(dir);
                    edit_json(data + "/train.json", [](json& j) { entry(j, 5)["r_Vo2To_vbs_true"][0] = "BIG"; });
                    std::string text = sq::read_text_file(data + "/train.json");
                    text.replace(text.find("\"BIG\""), 5, "1e999");
                    write(data + "/train.json", text);
                    keep = earlier_run(dir);
                    return train_into(data, keep);
                  }, {"train.json", "1e999"}});
  rows.push_back({"labels: empty file", [](const std::string& dir, std::string& keep) {
                    const std::string data = copy_dataset(dir);
                    write(data + "/train.json", "");
                    keep = earlier_run(dir);
                    return train_into(data, keep);
                  }, {"train.json"}});
  rows.push_back({"labels: truncated file", [](const std::string& dir, std::string& keep) {
                    const std::string data = copy_dataset(dir);
                    truncate_half(data + "/train.json");
                    keep = earlier_run(dir);
                    return train_into(data, keep);
                  }, {"train.json"}});
  // --- train: camera.json ---
  for (const auto& [name, edit, expect] : std::vector<std::tuple<std::string, std::function<void(json&)>, std::vector<std::string>>>{
           {"fx missing", [](json& j) { j.erase("fx"); }, {"'fx'", "missing"}},
           {"fx negative", [](json& j) { j["fx"] = -100; }, {"fx", "positive"}},
           {"Nu fractional", [](json& j) { j["Nu"] = 160.5; }, {"Nu", "whole pixel counts"}},
           {"Nv huge", [](json& j) { j["Nv"] = 1e12; }, {"Nu, Nv", "1..65535"}},
           {"distCoeffs text", [](json& j) { j["distCoeffs"] = {0.1, "x"}; }, {"distCoeffs", "\"x\""}},
       })
    rows.push_back({"camera: " + name, [edit = edit](const std::string& dir, std::string& keep) {
                      const std::string data = copy_dataset(dir);
                      edit_json(data + "/camera.json", edit);
                      keep = earlier_run(dir);
                      return train_into(data, keep);
                    }, [e = expect] { auto v = e; v.push_back("camera.json"); return v; }()});
  // --- eval / predict: images ---
  rows.push_back({"image: not an image", [](const std::string& dir, std::string& keep) {
                    const std::string data = copy_dataset(dir);
                    const std::string img = data + "/images/test/" + sq::read_json_file(data + "/test.json")[0]["filename"].get<std::string>();
                    write(img, "GIF89a but not really an image");
                    keep = dir + "/earlier.csv";
                    write(keep, "earlier\n");
                    return "predict --data " + data + " --checkpoint " + fixture().float_ckpt + " --out " + keep + " --workers 0";
                  }, {"cannot decode image", "/images/test/"}});
  rows.push_back({"image: another size", [](const std::string& dir, std::string& keep) {
                    const std::string data = copy_dataset(dir);
                    const std::string name = sq::read_json_file(data + "/test.json")[1]["filename"].get<std::string>();
                    const std::string img = data + "/images/test/" + name;
                    cv::imwrite(img, cv::Mat(50, 80, CV_8UC1, cv::Scalar(90)));
                    keep = dir + "/earlier.csv";
                    write(keep, "earlier\n");
                    return "predict --data " + data + " --checkpoint " + fixture().float_ckpt + " --out " + keep + " --workers 0";
                  }, {"80x50", "160x100", "camera's size"}});
  rows.push_back({"image: missing", [](const std::string& dir, std::string& keep) {
                    const std::string data = copy_dataset(dir);
                    fs::remove_all(data + "/images/test");
                    keep = dir + "/earlier.csv";
                    write(keep, "earlier\n");
                    return "predict --data " + data + " --checkpoint " + fixture().float_ckpt + " --out " + keep + " --workers 0";
                  }, {"/images/test/"}});
  // --- train --bits: bit-width configs ---
  for (const auto& [name, text, expect] : std::vector<std::tuple<std::string, std::string, std::vector<std::string>>>{
           {"empty file", "", {}},
           {"weight bits 9", R"({"format": "spacequant.bitwidths/1", "default": {"weight_bits": 9, "act_bits": 8}})", {"weight_bits", "9"}},
           {"weight bits text", R"({"format": "spacequant.bitwidths/1", "default": {"weight_bits": "four", "act_bits": 8}})", {"weight_bits"}},
           {"fractional act bits", R"({"format": "spacequant.bitwidths/1", "default": {"weight_bits": 4, "act_bits": 4.5}})", {"act_bits"}},
           {"unknown layer", R"({"format": "spacequant.bitwidths/1", "default": {"weight_bits": 4, "act_bits": 4}, "layers": {"features.99.conv": {"weight_bits": 2}}})", {"features.99.conv"}},
           {"unknown key", R"({"format": "spacequant.bitwidths/1", "defaults": {"weight_bits": 4, "act_bits": 4}})", {"defaults"}},
       })
    rows.push_back({"bits: " + name, [text = text](const std::string& dir, std::string& keep) {
                      write(dir + "/bits.json", text);
                      keep = earlier_run(dir);
                      return train_into(fixture().data, keep, " --bits " + dir + "/bits.json");
                    }, [e = expect] { auto v = e; v.push_back("bits.json"); return v; }()});
  // --- eval: checkpoints ---
  for (const auto& [name, spoil, expect] : std::vector<std::tuple<std::string, std::function<void(const std::string&)>, std::vector<std::string>>>{
           {"empty file", [](const std::string& p) { write(p, ""); }, {}},
           {"truncated", [](const std::string& p) { truncate_half(p); }, {}},
           {"a byte flipped at 40%", [](const std::string& p) { flip_byte(p, 0.4); }, {}},
           {"a byte flipped at 75%", [](const std::string& p) { flip_byte(p, 0.75); }, {}},
           {"a torch.save state dict", [](const std::string& p) {
              fs::copy_file(std::string(SPACEQUANT_SOURCE_DIR) + "/fuzz/corpus/torch_zip/state_dict.pt", p, fs::copy_options::overwrite_existing);
            }, {}},
       })
    rows.push_back({"checkpoint: " + name, [spoil = spoil](const std::string& dir, std::string& keep) {
                      fs::copy_file(fixture().float_ckpt, dir + "/model.pt");
                      spoil(dir + "/model.pt");
                      keep = dir + "/earlier.json";
                      write(keep, "{}\n");
                      return "eval --data " + fixture().data + " --checkpoint " + dir + "/model.pt --json " + keep + " --workers 0";
                    }, [e = expect] { auto v = e; v.push_back("model.pt"); return v; }()});
  rows.push_back({"checkpoint: --init of another width", [](const std::string& dir, std::string& keep) {
                    keep = earlier_run(dir);
                    return "train --data " + fixture().data + " --out " + keep + " --force --epochs 1 --image-size 48x64 "
                           "--width-mult 0.5 --ori-bins 4 --threads 1 --workers 0 --init " + fixture().float_ckpt;
                  }, {"--init", "last.pt", "width 0.25", "width 0.5"}});
  rows.push_back({"checkpoint: --init of another bin count", [](const std::string& dir, std::string& keep) {
                    keep = earlier_run(dir);
                    return "train --data " + fixture().data + " --out " + keep + " --force --epochs 1 --image-size 48x64 "
                           "--width-mult 0.25 --ori-bins 6 --threads 1 --workers 0 --init " + fixture().float_ckpt;
                  }, {"--init", "last.pt", "4 ori bins", "6"}});
  rows.push_back({"import: a state dict of another model", [](const std::string& dir, std::string& keep) {
                    keep = dir + "/earlier.pt";
                    fs::copy_file(fixture().float_ckpt, keep);
                    return "import --torch " + std::string(SPACEQUANT_SOURCE_DIR) + "/fuzz/corpus/torch_zip/state_dict.pt --out " +
                           keep + " --force --width-mult 0.25 --ori-bins 4";
                  }, {"state_dict.pt", "features.0.0.weight"}});
  // --- csim: the exported graph ---
  for (const auto& [name, spoil, expect] : std::vector<std::tuple<std::string, std::function<void(const std::string&)>, std::vector<std::string>>>{
           {"graph.json digit changed", [](const std::string& e) {
              std::string s = sq::read_text_file(e + "/int/graph.json");
              const size_t at = s.find("\"output_scale\": ") + 18;
              s[at] = s[at] == '9' ? '1' : s[at] + 1;
              write(e + "/int/graph.json", s);
            }, {"graph.json", "checksum"}},
           {"graph.json truncated", [](const std::string& e) { truncate_half(e + "/int/graph.json"); }, {"graph.json"}},
           {"graph.json missing", [](const std::string& e) { fs::remove(e + "/int/graph.json"); }, {"graph.json", "missing"}},
           {"weight array byte flipped", [](const std::string& e) { flip_byte(e + "/int/features.1.conv.0.0.weights.npy", 0.9); },
            {"features.1.conv.0.0.weights.npy", "checksum"}},
           {"threshold array removed", [](const std::string& e) { fs::remove(e + "/int/features.1.conv.0.2.thresholds.npy"); },
            {"features.1.conv.0.2.thresholds.npy", "does not exist"}},
       })
    rows.push_back({"export: " + name, [spoil = spoil](const std::string& dir, std::string& keep) {
                      fs::copy(fixture().export_dir, dir + "/export", fs::copy_options::recursive);
                      spoil(dir + "/export");
                      keep = dir + "/earlier.json";
                      write(keep, "{}\n");
                      return "csim --export " + dir + "/export --data " + fixture().data + " --count 1 --json " + keep;
                    }, expect});
  // --- score: Kelvins CSV ---
  auto score_row = [](const std::string& name, const std::function<std::string(const json&)>& csv,
                      std::vector<std::string> expect) {
    expect.push_back("sub.csv");
    return Row{"score: " + name, [csv](const std::string& dir, std::string& keep) {
                 write(dir + "/sub.csv", csv(sq::read_json_file(fixture().data + "/train.json")));
                 keep = dir + "/earlier.json";
                 write(keep, "{}\n");
                 return "score --pred " + dir + "/sub.csv --labels " + fixture().data + "/train.json --json " + keep;
               }, expect};
  };
  auto rows_of = [](const json& labels, size_t n, const std::string& extra_row) {
    std::string s;
    for (size_t i = 0; i < n; ++i) {
      const auto& e = labels[i];
      s += e["filename"].get<std::string>();
      for (const auto& v : e["q_vbs2tango"]) s += "," + std::to_string(v.get<double>());
      for (const auto& v : e["r_Vo2To_vbs_true"]) s += "," + std::to_string(v.get<double>());
      s += "\n";
    }
    return s + extra_row;
  };
  rows.push_back(score_row("empty file", [](const json&) { return std::string(); }, {}));
  rows.push_back(score_row("a prediction missing", [rows_of](const json& l) { return rows_of(l, l.size() - 1, ""); },
                           {sq::read_json_file(f.data + "/train.json").back()["filename"].get<std::string>()}));
  rows.push_back(score_row("seven columns", [rows_of](const json& l) { return rows_of(l, l.size(), "img_x.jpg,1,0,0,0,1,2\n"); },
                           {"8 comma-separated columns", "got 7"}));
  rows.push_back(score_row("NaN value", [rows_of](const json& l) { return rows_of(l, l.size(), "img_x.jpg,nan,0,0,0,1,2,3\n"); },
                           {"not finite", "'nan'"}));
  rows.push_back(score_row("duplicate row", [rows_of](const json& l) {
                   const std::string all = rows_of(l, l.size(), "");
                   return all + all.substr(0, all.find('\n') + 1);
                 }, {sq::read_json_file(f.data + "/train.json")[0]["filename"].get<std::string>()}));
  // --- allocate: results.jsonl ---
  for (const auto& [name, spoil, expect] : std::vector<std::tuple<std::string, std::function<std::string(std::string)>, std::vector<std::string>>>{
           {"empty file", [](std::string) { return std::string(); }, {}},
           {"truncated line", [](std::string s) { return s.substr(0, s.size() / 2); }, {"line"}},
           {"score a string", [](std::string s) {
              const size_t at = s.find("\"esa_score\":");
              const size_t end = s.find(',', at);
              return s.substr(0, at) + "\"esa_score\":\"high\"" + s.substr(end);
            }, {"esa_score"}},
       })
    rows.push_back({"allocate: " + name, [spoil = spoil](const std::string& dir, std::string& keep) {
                      write(dir + "/results.jsonl", spoil(sq::read_text_file(fixture().results)));
                      keep = dir + "/earlier.json";
                      write(keep, "{}\n");
                      return "allocate --sensitivity " + dir + "/results.jsonl --out " + keep + " --force";
                    }, [e = expect] { auto v = e; v.push_back("results.jsonl"); return v; }()});
  // --- study --resume: study.json ---
  for (const auto& [name, spoil, expect] : std::vector<std::tuple<std::string, std::function<std::string(std::string)>, std::vector<std::string>>>{
           {"truncated", [](std::string s) { return s.substr(0, s.size() / 2); }, {}},
           {"wrong type", [](std::string s) {
              json j = json::parse(s);
              j["config"]["qat_epochs"] = "many";
              return j.dump();
            }, {"qat_epochs"}},
       })
    rows.push_back({"study: study.json " + name, [spoil = spoil](const std::string& dir, std::string& keep) {
                      keep = dir + "/study";
                      fs::create_directories(keep);
                      write(keep + "/study.json", spoil(sq::read_text_file(fixture().study_json)));
                      return "study --data " + fixture().data + " --out " + keep + " --resume";
                    }, [e = expect] { auto v = e; v.push_back("study.json"); return v; }()});
  // --- output directories ---
  rows.push_back({"output: train --out is a file", [](const std::string& dir, std::string& keep) {
                    keep = dir + "/run";
                    write(keep, "a file\n");
                    return train_into(fixture().data, keep);
                  }, {"/run", "not a directory"}});
  rows.push_back({"output: export --out is a file", [](const std::string& dir, std::string& keep) {
                    keep = dir + "/exp";
                    write(keep, "a file\n");
                    return "export --checkpoint " + fixture().quant_ckpt + " --out " + keep + " --format int --force";
                  }, {"/exp", "not a directory"}});
  rows.push_back({"output: predict into a read-only file system", [](const std::string& dir, std::string& keep) {
                    if (!mount_tmpfs(dir + "/mnt", true, "earlier.csv")) return std::string("SKIP");
                    keep = dir + "/mnt/earlier.csv";
                    return "predict --data " + fixture().data + " --checkpoint " + fixture().float_ckpt + " --out " + dir +
                           "/mnt/sub.csv --workers 0";
                  }, {"/mnt/sub.csv"}, true});
  rows.push_back({"output: export into a full file system", [](const std::string& dir, std::string& keep) {
                    if (!mount_tmpfs(dir + "/mnt", false, "earlier.txt")) return std::string("SKIP");
                    keep = dir + "/mnt/earlier.txt";
                    return "export --checkpoint " + fixture().quant_ckpt + " --out " + dir + "/mnt/exp --format int";
                  }, {"/mnt/exp"}, true});
  rows.push_back({"output: train into a full file system", [](const std::string& dir, std::string& keep) {
                    if (!mount_tmpfs(dir + "/mnt", false, "earlier.txt")) return std::string("SKIP");
                    keep = dir + "/mnt/earlier.txt";
                    return train_into(fixture().data, dir + "/mnt/run");
                  }, {"/mnt/run"}, true});
  return rows;
}

}  // namespace

TEST(BadInputCorpus, EveryRowIsANamedErrorAndLeavesEarlierOutputs) {
  const auto rows = corpus();
  int ran = 0, skipped = 0;
  for (size_t i = 0; i < rows.size(); ++i) {
    const Row& row = rows[i];
    SCOPED_TRACE(row.name);
    const std::string dir = base_dir() + "/row" + std::to_string(i);
    fs::create_directories(dir);
    std::string keep;
    const std::string args = row.make(dir, keep);
    if (args == "SKIP") {
      ++skipped;
      continue;
    }
    const std::string before = snapshot(keep);
    const auto r = run_cli(args);
    const std::string after = snapshot(keep);
    if (row.needs_mount) ::umount2(fs::path(keep).parent_path().c_str(), MNT_DETACH);
    ++ran;
    EXPECT_NE(r.rc, 0) << args << "\n" << r.output;
    EXPECT_THAT(r.output, ::testing::HasSubstr("error")) << args;
    for (const std::string& e : row.expect) EXPECT_THAT(r.output, ::testing::HasSubstr(e)) << args;
    // Never an unhandled exception or a crash: the CLI's one error line.
    EXPECT_THAT(r.output, ::testing::Not(::testing::HasSubstr("terminate called"))) << args;
    EXPECT_THAT(r.output, ::testing::Not(::testing::HasSubstr("Exception raised from"))) << args;
    EXPECT_FALSE(before.empty()) << "the row wrote no earlier output to keep";
    EXPECT_EQ(after, before) << "earlier output changed: " << keep;
  }
  std::printf("bad-input corpus: %zu rows, %d run, %d skipped%s\n", rows.size(), ran, skipped,
              skipped ? " (mounting a tmpfs is not permitted here)" : "");
  EXPECT_GE(ran, 50);
}
