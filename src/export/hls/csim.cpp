#include "export/hls/csim.h"

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "export/engine/code_files.h"
#include "export/engine/export_split.h"
#include "export/engine/int_graph_engine.h"
#include "export/formats/int_format.h"
#include "util/error.h"
#include "util/fs.h"
#include "util/shell.h"

namespace sq {

namespace fs = std::filesystem;

namespace {

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

std::string build_csim(const std::string& hls_dir, const std::string& build_dir, int jobs, bool* rebuilt) {
  SQ_CHECK(file_exists(join_path(hls_dir, "CMakeLists.txt")) && file_exists(join_path(hls_dir, "top.cpp")),
           "csim: '" << hls_dir << "' is not a generated HLS project (export --format hls writes one)");
  fs::create_directories(build_dir);
  const std::string log = join_path(build_dir, "build.log");
  const std::string exe = join_path(build_dir, "csim");
  const auto before = file_exists(exe) ? fs::last_write_time(exe) : fs::file_time_type::min();
  if (!file_exists(join_path(build_dir, "CMakeCache.txt")))
    run_logged("cmake -S " + shell_quote(hls_dir) + " -B " + shell_quote(build_dir) + " -DCMAKE_BUILD_TYPE=Release", log,
                "csim: configuring '" + hls_dir + "' with cmake");
  run_logged("cmake --build " + shell_quote(build_dir) + " -j " + std::to_string(std::max(1, jobs)), log,
              "csim: building '" + hls_dir + "'");
  SQ_CHECK(file_exists(exe), "csim: the build of '" << hls_dir << "' made no '" << exe << "'; see " << log);
  if (rebuilt) *rebuilt = fs::last_write_time(exe) != before;
  return exe;
}

CsimReport run_csim(const CsimOptions& o, const std::vector<std::vector<float>>& images) {
  const std::string hls_dir = join_path(o.export_dir, "hls"), int_dir = join_path(o.export_dir, "int");
  SQ_CHECK(file_exists(join_path(int_dir, "graph.json")),
           "csim: '" << int_dir << "/graph.json' is missing: csim compares with the export's integer graph "
                        "(export --format hls writes it too)");
  const std::string design_path = join_path(hls_dir, "design.json");
  SQ_CHECK(file_exists(design_path), "csim: '" << design_path << "' is missing (export --format hls writes it)");
  const nlohmann::json design = read_json_file(design_path);
  SQ_CHECK(!images.empty(), "csim: no images to simulate");

  const IntGraphEngine engine(read_int_graph(int_dir));  // checked before the (slow) build
  CsimReport r;
  const std::string build_dir = o.build_dir.empty() ? join_path(hls_dir, "build") : o.build_dir;
  auto t0 = std::chrono::steady_clock::now();
  r.executable = build_csim(hls_dir, build_dir, o.jobs, &r.rebuilt);
  r.build_seconds = seconds_since(t0);

  const std::vector<int32_t> input = input_codes(engine, images, "csim");
  const std::string run_dir = join_path(build_dir, "run");
  fs::create_directories(run_dir);
  const std::string in_path = join_path(run_dir, "input.bin"), out_path = join_path(run_dir, "output.bin");
  const std::string cycles_path = join_path(run_dir, "cycles.json");
  fs::remove(out_path);
  write_codes(in_path, input);
  t0 = std::chrono::steady_clock::now();
  const std::string cmd = shell_quote(r.executable) + " " + shell_quote(in_path) + " " + shell_quote(out_path) + " " +
                          shell_quote(cycles_path);
  const int rc = std::system((cmd + " 2> " + shell_quote(join_path(run_dir, "csim.log"))).c_str());
  r.run_seconds = seconds_since(t0);
  SQ_CHECK(rc == 0, "csim: '" << r.executable << "' failed (exit status " << rc << "): "
                              << read_text_file(join_path(run_dir, "csim.log")));

  const Value& out = engine.output();
  const size_t out_size = static_cast<size_t>(out.shape[0] * out.shape[1] * out.shape[2]);
  r.output_codes = read_codes(out_path, out_size * images.size());
  r.output_shape = out.shape;
  r.images = static_cast<int>(images.size());
  const CodeComparison c = compare_with_engine(engine, images, r.output_codes, "csim");
  r.codes = c.codes;
  r.mismatches = c.mismatches;
  r.first_mismatches = c.first_mismatches;

  const nlohmann::json cycles = read_json_file(cycles_path).at("cycles_per_frame");
  auto counted = [&](const std::string& counter) {
    SQ_CHECK(cycles.contains(counter), "csim: '" << cycles_path << "' has no cycles of '" << counter << "'");
    return cycles.at(counter).get<int64_t>();
  };
  auto note = [&](const CsimUnitCycles& u) {
    r.units.push_back(u);
    if (u.simulated > r.simulated_cycles) {
      r.simulated_cycles = u.simulated;
      r.simulated_bottleneck = u.name;
    }
  };
  for (const auto& u : design.at("units")) {
    CsimUnitCycles c{u.at("name"), u.at("kind"), u.at("estimated_cycles"), 0};
    for (const auto& counter : u.at("counters")) c.simulated = std::max(c.simulated, counted(counter));
    note(c);
  }
  for (const auto& name : design.at("converters")) note({name, "StreamingDataWidthConverter", 0, counted(name)});
  r.estimated_cycles = design.at("estimated_cycles_per_frame");
  r.estimated_bottleneck = design.at("bottleneck");
  return r;
}

std::vector<std::vector<float>> csim_images(const std::string& data, const std::string& export_dir,
                                            const std::string& split, int count) {
  const torch::Tensor images = export_split_batch(data, export_dir, split, count, "csim").images;
  std::vector<std::vector<float>> out(images.size(0));
  for (int64_t i = 0; i < images.size(0); ++i) {
    const torch::Tensor x = images[i].contiguous();
    out[i].assign(x.data_ptr<float>(), x.data_ptr<float>() + x.numel());
  }
  return out;
}

nlohmann::json csim_report_json(const CsimReport& r) {
  nlohmann::json units = nlohmann::json::array();
  for (const auto& u : r.units)
    units.push_back({{"name", u.name}, {"kind", u.kind}, {"estimated_cycles", u.estimated}, {"simulated_cycles", u.simulated}});
  return {{"bit_exact", r.bit_exact()},
          {"images", r.images},
          {"codes", r.codes},
          {"mismatches", r.mismatches},
          {"first_mismatches", r.first_mismatches},
          {"estimated_cycles_per_frame", r.estimated_cycles},
          {"estimated_bottleneck", r.estimated_bottleneck},
          {"simulated_cycles_per_frame", r.simulated_cycles},
          {"simulated_bottleneck", r.simulated_bottleneck},
          {"executable", r.executable},
          {"rebuilt", r.rebuilt},
          {"build_seconds", r.build_seconds},
          {"run_seconds", r.run_seconds},
          {"units", units}};
}

std::string csim_report_text(const CsimReport& r) {
  std::ostringstream out;
  char line[320];
  out << "| unit | kind | estimated cycles | csim cycles |\n|---|---|---|---|\n";
  for (const auto& u : r.units) {
    std::snprintf(line, sizeof line, "| %s | %s | %s | %lld |\n", u.name.c_str(), u.kind.c_str(),
                  u.estimated ? std::to_string(u.estimated).c_str() : "-", static_cast<long long>(u.simulated));
    out << line;
  }
  std::snprintf(line, sizeof line,
                "\ncycles per frame: estimated %lld (%s), csim %lld (%s)\n"
                "%d images, %lld output codes: %lld differ from the integer engine -> %s\n",
                static_cast<long long>(r.estimated_cycles), r.estimated_bottleneck.c_str(),
                static_cast<long long>(r.simulated_cycles), r.simulated_bottleneck.c_str(), r.images,
                static_cast<long long>(r.codes), static_cast<long long>(r.mismatches),
                r.bit_exact() ? "BIT-EXACT" : "MISMATCH");
  out << line;
  for (const auto& m : r.first_mismatches) out << "  " << m << "\n";
  return out.str();
}

}  // namespace sq
