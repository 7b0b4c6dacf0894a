#include "sensitivity/compare_maps.h"

#include <torch/torch.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <random>
#include <set>
#include <sstream>

#include "data/dataset.h"
#include "sensitivity/fpga_budget.h"
#include "models/layer_table.h"
#include "quant/bitwidth_config.h"
#include "sensitivity/controls.h"
#include "sensitivity/paired_stats.h"
#include "train/checkpoint.h"
#include "train/divergence.h"
#include "train/distributed.h"
#include "train/evaluation.h"
#include "util/chart.h"
#include "util/error.h"
#include "util/fs.h"

namespace sq {

namespace fs = std::filesystem;

namespace {

constexpr const char* kFormat = "spacequant.compare-maps/1";
constexpr uint64_t kHoldoutSeed = 20260101;  // the holdout's draw: one per dataset, whatever the runs' seeds

std::string run_dir(const CompareMapsConfig& c, const std::string& map, int seed) {
  return join_path(c.out, "runs/" + map + "/seed" + std::to_string(seed));
}

// What must agree between a comparison and its --resume.
nlohmann::json recorded_config(const CompareMapsConfig& c) {
  nlohmann::json maps = nlohmann::json::array();
  for (const auto& [name, cfg] : c.maps) maps.push_back({{"name", name}, {"config", cfg}});
  return {{"format", kFormat},
          {"maps", maps},
          {"seeds", c.seeds},
          {"first_seed", c.train.seed},
          {"selection_split", c.selection_split},
          {"report_split", c.report_split},
          {"holdout_fraction", c.holdout_fraction},
          {"train", train_config_to_json(c.train)}};
}

void check_config(const CompareMapsConfig& c) {
  SQ_CHECK(!c.out.empty(), "compare-maps: --out is required");
  SQ_CHECK(c.maps.size() >= 2, "compare-maps: --maps names " << c.maps.size() << " map(s); a comparison needs at least 2");
  SQ_CHECK(c.seeds >= 1 && c.seeds <= 100, "compare-maps: --seeds " << c.seeds << " is outside 1..100");
  SQ_CHECK(c.selection_split == "val", "compare-maps: --selection-split '" << c.selection_split << "': allowed: val");
  SQ_CHECK(c.report_split == "auto" || c.report_split == "test" || c.report_split == "holdout",
           "compare-maps: --report-split '" << c.report_split << "': allowed: test, holdout, auto");
  SQ_CHECK(c.holdout_fraction > 0 && c.holdout_fraction <= 0.5,
           "compare-maps: --holdout-fraction " << c.holdout_fraction << " is outside (0, 0.5]");
  SQ_CHECK(c.margin > 0, "compare-maps: --margin " << c.margin << " must be above 0");
  const LayerTable table = LayerTable::build(c.train.model);
  for (const auto& [name, cfg] : c.maps) {
    const BitWidthConfig bits = BitWidthConfig::load(cfg, table);
    SQ_CHECK(!bits.is_float(), "compare-maps: map '" << name << "' (" << cfg << ") is Float32; every map is a quantized one");
  }
}

nlohmann::json names_of(const std::vector<Sample>& samples) {
  nlohmann::json j = nlohmann::json::array();
  for (const auto& s : samples) j.push_back(s.filename);
  return j;
}

// The runs' split and the report images, made once (DIR/split.json, DIR/holdout.json,
// DIR/report_split.json) and read back on --resume.
std::vector<Sample> prepare_splits(const CompareMapsConfig& c, const Dataset& ds, bool writer) {
  const std::string record = join_path(c.out, "report_split.json");
  if (c.resume && file_exists(record)) {
    std::map<std::string, const Sample*> by_name;
    for (const auto* list : {&ds.train, &ds.validation, &ds.test})
      for (const auto& s : *list) by_name.emplace(s.filename, &s);
    std::vector<Sample> report;
    const nlohmann::json recorded = read_json_file(record);
    for (const auto& f : recorded.at("filenames")) {
      auto it = by_name.find(f.get<std::string>());
      SQ_CHECK(it != by_name.end(), "'" << record << "': report image '" << f.get<std::string>() << "' is not in the dataset '"
                                        << ds.root << "'");
      report.push_back(*it->second);
    }
    return report;
  }
  const std::vector<Sample> train = samples_for_split(ds, c.train.init, "train");
  const std::vector<Sample> val = samples_for_split(ds, c.train.init, "val");
  bool labelled_test = !ds.test.empty();
  for (const auto& s : ds.test) labelled_test = labelled_test && s.has_label;
  std::string split = c.report_split;
  if (split == "auto") split = labelled_test ? "test" : "holdout";
  SQ_CHECK(split != "test" || labelled_test, "compare-maps: --report-split test: the dataset '"
                                                 << ds.root << "' has " << ds.test.size()
                                                 << " test images and not all are labelled; use --report-split holdout");
  std::vector<Sample> kept = train, report;
  if (split == "holdout") {
    std::vector<size_t> order(train.size());
    for (size_t i = 0; i < order.size(); ++i) order[i] = i;
    std::mt19937_64 rng(kHoldoutSeed);
    std::shuffle(order.begin(), order.end(), rng);
    const size_t n = static_cast<size_t>(std::llround(c.holdout_fraction * static_cast<double>(train.size())));
    SQ_CHECK(n >= 2 && n + 1 < train.size(), "compare-maps: a holdout of " << n << " of " << train.size()
                                                                           << " training images is too small or too large");
    std::set<size_t> held(order.begin(), order.begin() + static_cast<long>(n));
    kept.clear();
    for (size_t i = 0; i < train.size(); ++i) (held.count(i) ? report : kept).push_back(train[i]);
  } else {
    report = ds.test;
  }
  if (writer) {
    write_json_atomic(join_path(c.out, "split.json"), {{"method", "compare-maps (" + split + ")"},
                                                        {"seed", kHoldoutSeed},
                                                        {"train", names_of(kept)},
                                                        {"val", names_of(val)}});
    if (split == "holdout") write_label_file(join_path(c.out, "holdout.json"), report);
    write_json_atomic(record, {{"split", split},
                               {"images", report.size()},
                               {"filenames", names_of(report)},
                               {"selection_split", "val"},
                               {"selection_images", val.size()},
                               {"training_images", kept.size()},
                               {"note", split == "holdout"
                                            ? "a holdout of the init's training images: no QAT run trains or selects on "
                                              "them (the Float32 init was trained before and may have seen them)"
                                            : "the dataset's labelled test split: no run trains or selects on it"}});
  }
  return report;
}

// Each image's ESA score (e_q in rad + e_t / ||t||) of a checkpoint, in `samples` order.
std::vector<double> image_scores(const std::string& ckpt, const std::vector<Sample>& samples, const Camera& camera,
                                 const TrainConfig& t, PoseMetrics* metrics) {
  std::vector<Prediction> predictions;
  *metrics = evaluate_checkpoint(ckpt, samples, camera, {t.batch, t.workers, t.device}, &predictions);
  std::map<std::string, const Pose*> by_name;
  for (const auto& p : predictions) by_name[p.filename] = &p.pose;
  std::vector<double> scores;
  for (const auto& s : samples) {
    auto it = by_name.find(s.filename);
    SQ_CHECK(it != by_name.end(), "compare-maps: no prediction for '" << s.filename << "'");
    MetricsAccumulator one;
    one.add(*it->second, s.pose);
    scores.push_back(one.result().esa_score);
  }
  return scores;
}

void train_and_score(const CompareMapsConfig& c, const std::string& map, const std::string& cfg, int seed,
                     const std::vector<Sample>& report, const Dataset& ds) {
  const std::string dir = run_dir(c, map, seed);
  const std::string result = join_path(dir, "result.json");
  if (file_exists(result)) return;
  TrainConfig t = c.train;
  t.out = dir;
  t.bits = cfg;
  t.seed = c.train.seed + static_cast<uint64_t>(seed - 1);  // seed k: the same for every map
  t.split_seed = 0;
  t.split_file = fs::absolute(join_path(c.out, "split.json")).string();
  t.resume = file_exists(join_path(dir, "last.pt")) && file_exists(join_path(dir, "config.json"));
  t.force = !t.resume;
  std::printf("compare-maps: %s seed %d (%s)%s\n", map.c_str(), seed, cfg.c_str(), t.resume ? ", resumed" : "");
  std::fflush(stdout);
  Distributed& dist = Distributed::instance({c.train.dist_backend, c.train.dist_timeout}, c.train.device);
  TrainResult tr;
  try {
    tr = train(t);
  } catch (const TrainingDiverged& d) {
    // Recorded, never scored: the map's verdicts say "diverged" and the others go on.
    if (dist.rank() == 0) {
      const nlohmann::json record = diverged_to_json(d);
      write_json_atomic(result, {{"map", map}, {"config", cfg}, {"seed_index", seed}, {"seed", t.seed}, {"diverged", record}});
      std::printf("compare-maps: %s seed %d %s: %s\n", map.c_str(), seed, diverged_text(record).c_str(), d.what());
    }
    dist.barrier("compare-maps run");
    return;
  }
  if (dist.rank() == 0) {
    PoseMetrics m;
    const std::vector<double> scores = image_scores(join_path(dir, "best.pt"), report, ds.camera, t, &m);
    const nlohmann::json best = read_checkpoint_meta(join_path(dir, "best.pt")).train_state;
    nlohmann::json filenames = names_of(report);
    write_json_atomic(result, {{"map", map},
                               {"config", cfg},
                               {"seed_index", seed},
                               {"seed", t.seed},
                               {"best_epoch", best.value("best_epoch", tr.best_epoch)},
                               {"selection", metrics_to_json(tr.history.empty() ? PoseMetrics{} : tr.best)},
                               {"report", metrics_to_json(m)},
                               {"filenames", filenames},
                               {"scores", scores}});
    std::printf("compare-maps: %s seed %d: report ESA %.4f (selected epoch %d on val)\n", map.c_str(), seed, m.esa_score,
                best.value("best_epoch", tr.best_epoch));
  }
  dist.barrier("compare-maps run");
}

std::string fmt(const char* f, double v) {
  char b[64];
  std::snprintf(b, sizeof b, f, v);
  return b;
}

std::string interval_text(const nlohmann::json& ci) {
  return "[" + fmt("%.4f", ci.at(0).get<double>()) + ", " + fmt("%.4f", ci.at(1).get<double>()) + "]";
}
// A map's mean ESA in the tables: the number, "diverged" or "(incomplete)".
std::string esa_text(const nlohmann::json& m) {
  if (m.contains("diverged")) return "diverged";
  return m.contains("esa_mean") ? fmt("%.4f", m.at("esa_mean").get<double>()) : std::string("(incomplete)");
}

std::string signed_interval_text(const nlohmann::json& ci) {
  return "[" + fmt("%+.4f", ci.at(0).get<double>()) + ", " + fmt("%+.4f", ci.at(1).get<double>()) + "]";
}

}  // namespace

CompareMapsConfig with_init_model(CompareMapsConfig c) {
  SQ_CHECK(!c.train.init.empty(), "--init (the Float32 checkpoint every map starts from) is required");
  SQ_CHECK(file_exists(c.train.init), "--init '" << c.train.init << "' does not exist");
  ModelConfig model = read_checkpoint_meta(c.train.init).model;
  if (c.train.model.image_h > 0 && c.train.model.image_w > 0) {
    model.image_h = c.train.model.image_h;
    model.image_w = c.train.model.image_w;
  }
  c.train.model = model;
  return c;
}

std::vector<std::pair<std::string, std::string>> parse_map_list(const std::string& text) {
  std::vector<std::pair<std::string, std::string>> out;
  std::set<std::string> names;
  std::stringstream ss(text);
  for (std::string item; std::getline(ss, item, ',');) {
    const size_t eq = item.find('=');
    SQ_CHECK(eq != std::string::npos && eq > 0 && eq + 1 < item.size(),
             "--maps item '" << item << "' is not NAME=CFG (CFG: a preset or a bit-width config file)");
    const std::string name = item.substr(0, eq);
    for (char ch : name)
      SQ_CHECK(std::isalnum(static_cast<unsigned char>(ch)) || ch == '_' || ch == '-' || ch == '.',
               "--maps name '" << name << "': allowed are letters, digits, '_', '-' and '.'");
    SQ_CHECK(names.insert(name).second, "--maps names '" << name << "' twice");
    out.push_back({name, item.substr(eq + 1)});
  }
  return out;
}

nlohmann::json summarize_comparison(const CompareMapsConfig& config) {
  const CompareMapsConfig c = with_init_model(config);
  const LayerTable table = LayerTable::build(c.train.model);
  // FPGA cost of each map at the target rate: its layers' units priced by the cost model.
  std::vector<BitWidthConfig> configs;
  for (const auto& [name, cfg] : c.maps) configs.push_back(BitWidthConfig::load(cfg, table));
  const BudgetCosts fpga = fpga_costs(table, {}, {}, {c.target_fps, c.clock_mhz, board_by_name(c.board)}, configs);
  nlohmann::json maps = nlohmann::json::array(), pairs = nlohmann::json::array();
  std::vector<SeedImageScores> scores(c.maps.size());
  std::vector<bool> complete(c.maps.size(), true);
  std::vector<std::string> diverged(c.maps.size());  // the first diverged seed, in words
  BootstrapOptions bo;
  bo.resamples = c.bootstrap_resamples;
  for (size_t m = 0; m < c.maps.size(); ++m) {
    const auto& [name, cfg] = c.maps[m];
    const std::vector<double> used = map_fpga_cost(fpga, configs[m]);
    nlohmann::json seeds = nlohmann::json::array();
    std::vector<std::string> filenames;
    for (int k = 1; k <= c.seeds; ++k) {
      const std::string path = join_path(run_dir(c, name, k), "result.json");
      if (!file_exists(path)) {
        complete[m] = false;
        continue;
      }
      const nlohmann::json r = read_json_file(path);
      if (r.contains("diverged")) {
        seeds.push_back({{"seed", r.at("seed")}, {"diverged", r.at("diverged")}});
        if (diverged[m].empty())
          diverged[m] = name + " seed " + std::to_string(k) + " " + diverged_text(r.at("diverged"));
        continue;
      }
      const auto f = r.at("filenames").get<std::vector<std::string>>();
      SQ_CHECK(filenames.empty() || f == filenames, "'" << path << "' scored other images than the map's other seeds");
      filenames = f;
      scores[m].push_back(r.at("scores").get<std::vector<double>>());
      seeds.push_back({{"seed", r.at("seed")},
                       {"report_esa", r.at("report").at("esa_score")},
                       {"selection_esa", r.at("selection").at("esa_score")},
                       {"best_epoch", r.at("best_epoch")}});
    }
    nlohmann::json j = {{"name", name},
                        {"config", cfg},
                        {"seeds_done", seeds.size()},
                        {"seeds", seeds},
                        {"weight_kbits", weight_kbits(configs[m], table)},
                        {"fpga", {{"lut", used.at(0)}, {"bram18", used.at(1)}}}};
    if (!diverged[m].empty()) {
      j["diverged"] = diverged[m];
    } else if (complete[m]) {
      const Interval i = bootstrap_mean(scores[m], 0.95, bo);
      j["esa_mean"] = i.mean;
      j["esa_ci95"] = {i.low, i.high};
    }
    maps.push_back(j);
  }
  for (size_t x = 0; x < c.maps.size(); ++x)
    for (size_t y = x + 1; y < c.maps.size(); ++y) {
      if (!complete[x] || !complete[y]) continue;
      if (!diverged[x].empty() || !diverged[y].empty()) {
        pairs.push_back({{"a", c.maps[x].first},
                         {"b", c.maps[y].first},
                         {"verdict", "diverged"},
                         {"reason", diverged[!diverged[x].empty() ? x : y]}});
        continue;
      }
      SQ_CHECK(scores[x][0].size() == scores[y][0].size(),
               "compare-maps: '" << c.maps[x].first << "' and '" << c.maps[y].first << "' were scored on different images");
      const PairComparison p = compare_paired(scores[x], scores[y], c.margin, bo);
      pairs.push_back({{"a", c.maps[x].first},
                       {"b", c.maps[y].first},
                       {"difference", p.difference95.mean},
                       {"ci95", {p.difference95.low, p.difference95.high}},
                       {"ci90", {p.difference90.low, p.difference90.high}},
                       {"verdict", verdict_name(p.verdict)},
                       {"reason", p.reason}});
    }
  nlohmann::json split = file_exists(join_path(c.out, "report_split.json"))
                             ? read_json_file(join_path(c.out, "report_split.json"))
                             : nlohmann::json::object();
  return {{"format", kFormat},
          {"config", recorded_config(c)},
          {"report_split", split},
          {"margin", c.margin},
          {"bootstrap_resamples", c.bootstrap_resamples},
          {"fpga_target", {{"target_fps", c.target_fps}, {"clock_mhz", c.clock_mhz}, {"board", c.board}}},
          {"maps", maps},
          {"pairs", pairs}};
}

std::string comparison_report_markdown(const nlohmann::json& j) {
  std::ostringstream out;
  const nlohmann::json& split = j.at("report_split");
  out << "# Bit-width maps compared\n\n";
  if (!split.empty())
    out << "Selected on `val` (" << split.value("selection_images", 0) << " images); reported on `"
        << split.value("split", std::string("?")) << "` (" << split.value("images", 0) << " images: "
        << split.value("note", std::string("")) << "). ESA per image, lower is better; 95% CIs from "
        << j.at("bootstrap_resamples").get<int>() << " bootstrap resamples of seeds and images. FPGA cost at "
        << fmt("%.0f", j.at("fpga_target").at("target_fps").get<double>()) << " FPS on the "
        << j.at("fpga_target").at("board").get<std::string>() << " (the layers' units, cost model).\n\n";
  out << "| map | config | seeds | ESA | 95% CI | per seed | weight kbits | LUT | BRAM18 |\n|---|---|---|---|---|---|---|---|---|\n";
  for (const auto& m : j.at("maps")) {
    std::string per_seed;
    for (const auto& s : m.at("seeds"))
      per_seed += (per_seed.empty() ? "" : ", ") +
                  (s.contains("diverged") ? std::string("diverged") : fmt("%.4f", s.at("report_esa").get<double>()));
    out << "| " << m.at("name").get<std::string>() << " | `" << m.at("config").get<std::string>() << "` | "
        << m.at("seeds_done").get<int>() << " | " << esa_text(m) << " | "
        << (m.contains("esa_ci95") ? interval_text(m.at("esa_ci95")) : std::string("")) << " | " << per_seed << " | "
        << fmt("%.1f", m.at("weight_kbits").get<double>()) << " | " << fmt("%.0f", m.at("fpga").at("lut").get<double>())
        << " | " << fmt("%.0f", m.at("fpga").at("bram18").get<double>()) << " |\n";
  }
  out << "\n## Pairs (a against b; a - b below 0: a is better)\n\n";
  if (j.at("pairs").empty()) {
    out << "(no two maps have all their seeds yet)\n";
  } else {
    out << "| a | b | a - b | 95% CI | 90% CI | verdict (margin " << fmt("%.3f", j.at("margin").get<double>())
        << ") |\n|---|---|---|---|---|---|\n";
    for (const auto& p : j.at("pairs")) {
      out << "| " << p.at("a").get<std::string>() << " | " << p.at("b").get<std::string>() << " | ";
      if (p.contains("difference"))
        out << fmt("%+.4f", p.at("difference").get<double>()) << " | " << signed_interval_text(p.at("ci95")) << " | "
            << signed_interval_text(p.at("ci90"));
      else
        out << " | | ";
      out << " | **" << p.at("verdict").get<std::string>() << "**: " << p.at("reason").get<std::string>() << " |\n";
    }
  }
  std::string diverged;
  for (const auto& m : j.at("maps"))
    if (m.contains("diverged")) diverged += "- " + m.at("diverged").get<std::string>() + "\n";
  if (!diverged.empty())
    out << "\n## Diverged runs\n\nA run that diverged after its retries is recorded, not scored; every verdict of "
           "its map is **diverged** (RUN/retries.json holds each retry):\n\n"
        << diverged;
  return out.str();
}

nlohmann::json run_compare_maps(const CompareMapsConfig& config) {
  const CompareMapsConfig c = with_init_model(config);
  check_config(c);
  Distributed& dist = Distributed::instance({c.train.dist_backend, c.train.dist_timeout}, c.train.device);
  const bool writer = dist.rank() == 0;
  const std::string config_path = join_path(c.out, "config.json");
  if (c.resume) {
    SQ_CHECK(file_exists(config_path), "compare-maps --resume: '" << config_path << "' is missing (not a comparison directory)");
    const nlohmann::json before = read_json_file(config_path), now = recorded_config(c);
    for (const auto& [key, value] : now.items())
      SQ_CHECK(before.contains(key) && before[key] == value,
               "compare-maps --resume: '" << key << "' differs from the run in '" << c.out << "' (" << config_path
                                          << "): " << (before.contains(key) ? before[key].dump() : "missing") << " there, "
                                          << value.dump() << " now");
  } else if (writer) {
    prepare_output_dir(c.out, c.force, "comparison directory");
    write_json_atomic(config_path, recorded_config(c));
  }
  dist.barrier("compare-maps start");
  const Dataset ds = open_dataset(c.train.data);
  const std::vector<Sample> report = prepare_splits(c, ds, writer);
  dist.barrier("compare-maps splits");
  // Seed-major: after seed k every map has k runs, so a stop leaves comparable maps.
  for (int k = 1; k <= c.seeds; ++k)
    for (const auto& [name, cfg] : c.maps) train_and_score(c, name, cfg, k, report, ds);
  const nlohmann::json j = summarize_comparison(c);
  if (writer) {
    write_json_atomic(join_path(c.out, "comparison.json"), j);
    write_file_atomic(join_path(c.out, "report.md"), comparison_report_markdown(j));
    std::printf("compare-maps: wrote %s and %s\n", join_path(c.out, "comparison.json").c_str(),
                join_path(c.out, "report.md").c_str());
  }
  return j;
}

namespace {

enum class MapKind { Allocated, Paper, Uniform, Random, Reversed, Other };

MapKind kind_of(const std::string& name) {
  if (name == "allocated") return MapKind::Allocated;
  if (name == "paper") return MapKind::Paper;
  if (name.rfind("uniform", 0) == 0) return MapKind::Uniform;
  if (name.rfind("random", 0) == 0) return MapKind::Random;
  if (name.rfind("reversed", 0) == 0) return MapKind::Reversed;
  return MapKind::Other;
}

const char* kind_label(MapKind k) {
  switch (k) {
    case MapKind::Allocated: return "allocated";
    case MapKind::Paper: return "paper map";
    case MapKind::Uniform: return "uniform";
    case MapKind::Random: return "random, equal cost";
    case MapKind::Reversed: return "reversed sensitivities";
    case MapKind::Other: return "other";
  }
  return "?";
}

double cost_of(const nlohmann::json& map, const std::string& x) {
  return x == "lut" ? map.at("fpga").at("lut").get<double>() : map.at("weight_kbits").get<double>();
}

void draw_marker(cv::Mat& img, cv::Point at, MapKind k) {
  const cv::Scalar ink = k == MapKind::Allocated ? chart::series_colour(0)
                         : k == MapKind::Paper   ? chart::kInk
                         : k == MapKind::Uniform ? chart::series_colour(1)
                         : k == MapKind::Random  ? chart::series_colour(2)
                                                 : chart::series_colour(3);
  switch (k) {
    case MapKind::Allocated: cv::circle(img, at, 6, ink, cv::FILLED, cv::LINE_AA); break;
    case MapKind::Paper: cv::drawMarker(img, at, ink, cv::MARKER_SQUARE, 11, 2, cv::LINE_AA); break;
    case MapKind::Uniform: cv::drawMarker(img, at, ink, cv::MARKER_DIAMOND, 12, 2, cv::LINE_AA); break;
    case MapKind::Random: cv::drawMarker(img, at, ink, cv::MARKER_CROSS, 11, 2, cv::LINE_AA); break;
    default: cv::drawMarker(img, at, ink, cv::MARKER_TRIANGLE_DOWN, 12, 2, cv::LINE_AA); break;
  }
}

}  // namespace

void write_pareto_figure(const std::vector<nlohmann::json>& comparisons, const std::string& x, const std::string& path) {
  SQ_CHECK(x == "weight_kbits" || x == "lut", "pareto: x '" << x << "': allowed: weight_kbits, lut");
  struct Point {
    double x, mean, low, high;
    MapKind kind;
  };
  std::vector<Point> points;
  for (const auto& c : comparisons) {
    size_t done = 0;
    for (const auto& m : c.at("maps")) {
      if (!m.contains("esa_mean")) continue;
      ++done;
      points.push_back({cost_of(m, x), m.at("esa_mean").get<double>(), m.at("esa_ci95").at(0).get<double>(),
                        m.at("esa_ci95").at(1).get<double>(), kind_of(m.at("name").get<std::string>())});
    }
    SQ_CHECK(done > 0, "pareto: a comparison has no map with all its seeds done");
  }
  double xlo = 1e300, xhi = -1e300, ylo = 1e300, yhi = -1e300;
  for (const auto& p : points) {
    xlo = std::min(xlo, p.x), xhi = std::max(xhi, p.x);
    ylo = std::min(ylo, p.low), yhi = std::max(yhi, p.high);
  }
  const double xpad = std::max(0.05 * (xhi - xlo), 1e-3 * std::max(1.0, xhi)), ypad = std::max(0.08 * (yhi - ylo), 1e-3);
  const int width = 760, height = 500, top = 70, bottom = height - 60, right = width - 30;
  cv::Mat img(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  const chart::Axis ay{ylo - ypad, yhi + ypad, false, bottom, top};
  const chart::Axis ax{xlo - xpad, xhi + xpad, false, chart::left_margin(ay), right};
  chart::draw_frame(img, ax, ay, "ESA against " + std::string(x == "lut" ? "LUT at the target frame rate" : "weight memory"),
                    x == "lut" ? "LUT (cost model, the layers' units)" : "weight memory (kbits)",
                    "ESA score (lower is better), 95% CI");
  // The allocated front first, under the markers.
  std::vector<cv::Point> front;
  for (const auto& p : points)
    if (p.kind == MapKind::Allocated) front.push_back({ax.px(p.x), ay.px(p.mean)});
  std::sort(front.begin(), front.end(), [](const cv::Point& a, const cv::Point& b) { return a.x < b.x; });
  if (front.size() > 1) cv::polylines(img, front, false, chart::series_colour(0), 2, cv::LINE_AA);
  std::set<MapKind> kinds;
  for (const auto& p : points) {
    const int px = ax.px(p.x);
    cv::line(img, {px, ay.px(p.low)}, {px, ay.px(p.high)}, chart::kGrid * 0.6, 1, cv::LINE_AA);
    draw_marker(img, {px, ay.px(p.mean)}, p.kind);
    kinds.insert(p.kind);
  }
  int lx = ax.p0 + 8;
  for (MapKind k : kinds) {
    draw_marker(img, {lx + 6, top - 22}, k);
    chart::text(img, kind_label(k), {lx + 16, top - 17}, chart::kTickScale);
    lx += 40 + chart::text_width(kind_label(k), chart::kTickScale);
  }
  chart::write_png(path, img);
}

std::string pareto_table_markdown(const std::vector<nlohmann::json>& comparisons, const std::vector<std::string>& names) {
  std::ostringstream out;
  out << "| comparison | map | weight kbits | LUT | ESA | 95% CI | allocated against it |\n|---|---|---|---|---|---|---|\n";
  for (size_t k = 0; k < comparisons.size(); ++k) {
    const auto& c = comparisons[k];
    std::map<std::string, std::string> verdict;
    for (const auto& p : c.at("pairs")) {
      if (p.at("a") == "allocated")
        verdict[p.at("b")] = p.at("verdict").get<std::string>() +
                             (p.contains("difference") ? " (" + fmt("%+.4f", p.at("difference").get<double>()) + " " +
                                                             signed_interval_text(p.at("ci95")) + ")"
                                                       : " (" + p.at("reason").get<std::string>() + ")");
      else if (p.at("b") == "allocated")  // b - a the other way round: the allocation's view
        verdict[p.at("a")] = "(" + p.at("a").get<std::string>() + " against allocated: " +
                             p.at("verdict").get<std::string>() + ")";
    }
    for (const auto& m : c.at("maps")) {
      const std::string name = m.at("name");
      out << "| " << names.at(k) << " | " << name << " | " << fmt("%.1f", m.at("weight_kbits").get<double>()) << " | "
          << fmt("%.0f", m.at("fpga").at("lut").get<double>()) << " | " << esa_text(m) << " | "
          << (m.contains("esa_ci95") ? interval_text(m.at("esa_ci95")) : std::string("")) << " | "
          << (verdict.count(name) ? verdict[name] : std::string(name == "allocated" ? "-" : "")) << " |\n";
    }
  }
  return out.str();
}

}  // namespace sq
