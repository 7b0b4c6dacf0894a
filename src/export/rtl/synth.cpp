#include "export/rtl/synth.h"

#include <sys/wait.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <regex>
#include <set>
#include <sstream>
#include <thread>

#include "util/checksum.h"
#include "util/error.h"
#include "util/fs.h"
#include "util/shell.h"

namespace sq {

namespace fs = std::filesystem;

XilinxCells& XilinxCells::operator+=(const XilinxCells& o) {
  lut_logic += o.lut_logic;
  lutram += o.lutram;
  srl += o.srl;
  ff += o.ff;
  carry += o.carry;
  bram18 += o.bram18;
  dsp += o.dsp;
  uram += o.uram;
  return *this;
}

XilinxCells parse_yosys_stat(const std::string& stat) {
  // The LUTs a distributed-RAM primitive occupies (UG574).
  static const std::map<std::string, int> lutram = {
      {"RAM16X1S", 1}, {"RAM32X1S", 1}, {"RAM64X1S", 1}, {"RAM128X1S", 2}, {"RAM256X1S", 4}, {"RAM512X1S", 8},
      {"RAM16X1D", 2}, {"RAM32X1D", 2}, {"RAM64X1D", 2}, {"RAM128X1D", 4}, {"RAM256X1D", 8},
      {"RAM32M", 4},   {"RAM64M", 4},   {"RAM32M16", 8}, {"RAM64M8", 8}};
  XilinxCells c;
  const size_t at = stat.rfind("Number of cells");
  if (at == std::string::npos) return c;
  std::istringstream in(stat.substr(at));
  std::string line;
  std::getline(in, line);
  static const std::regex cell(R"(^\s+(\S+)\s+(\d+)\s*$)");
  for (std::smatch m; std::getline(in, line);) {
    if (!std::regex_match(line, m, cell)) {
      if (line.find_first_not_of(" \t") == std::string::npos) continue;
      break;
    }
    const std::string name = m[1];
    const int64_t n = std::stoll(m[2]);
    if (std::regex_match(name, std::regex("LUT[1-6]"))) c.lut_logic += n;
    else if (lutram.count(name)) c.lutram += n * lutram.at(name);
    else if (name.rfind("SRL", 0) == 0) c.srl += n;
    else if (name.rfind("FD", 0) == 0) c.ff += n;
    else if (name.rfind("CARRY", 0) == 0) c.carry += n;
    else if (name.rfind("RAMB18", 0) == 0) c.bram18 += n;
    else if (name.rfind("RAMB36", 0) == 0) c.bram18 += 2 * n;
    else if (name.rfind("DSP48", 0) == 0) c.dsp += n;
    else if (name.rfind("URAM", 0) == 0) c.uram += n;
  }
  return c;
}

namespace {

struct Job {
  std::string module;                // the ooc wrapper
  std::vector<std::string> memories;  // relative to rtl/
  bool nodsp = false;
  std::string key, stat_path;
  XilinxCells cells;
  bool timed_out = false;
};

// The limit a block already timed out under (rtl/synth/KEY.timeout), 0 if none.
int timed_out_before(const std::string& stat_path) {
  const std::string marker = stat_path.substr(0, stat_path.size() - 5) + ".timeout";
  if (!file_exists(marker)) return 0;
  try {
    return std::stoi(read_text_file(marker));
  } catch (const std::exception&) {
    return 0;
  }
}

}  // namespace

SynthReport synth_rtl(const SynthOptions& o) {
  const auto t0 = std::chrono::steady_clock::now();
  const std::string rtl = fs::absolute(join_path(o.export_dir, "rtl")).string();
  const std::string design_path = join_path(rtl, "design.json");
  SQ_CHECK(file_exists(design_path), "synth-rtl: '" << design_path << "' is missing: export with --format rtl first");
  SQ_CHECK(file_exists(join_path(rtl, "ooc.v")), "synth-rtl: '" << rtl << "/ooc.v' is missing: export with --format rtl again");
  SQ_CHECK(program_on_path("yosys"), "synth-rtl: Yosys is not installed (apt-get install yosys; scripts/setup-deps.sh installs it)");
  const nlohmann::json design = read_json_file(design_path);
  SynthReport r;
  {
    const std::string log = join_path(rtl, "synth/yosys_version.txt");
    fs::create_directories(join_path(rtl, "synth"));
    run_logged("yosys -V > " + shell_quote(log), log + ".err", "synth-rtl: yosys -V");
    r.yosys = read_text_file(log);
    while (!r.yosys.empty() && r.yosys.back() == '\n') r.yosys.pop_back();
  }
  std::vector<std::string> lib_files;
  for (const auto& s : design.at("sources"))
    if (s.get<std::string>() != "spacequant_top.v") lib_files.push_back(s.get<std::string>());

  // The jobs and the groups they add to: units (their blocks), converters, FIFOs.
  std::vector<Job> jobs;
  std::map<std::string, size_t> group_of;
  auto group = [&](const std::string& name) -> SynthGroup& {
    if (!group_of.count(name)) {
      group_of[name] = r.groups.size();
      r.groups.push_back({name, {}, {}, 0, 0, 0, 0});
    }
    return r.groups[group_of[name]];
  };
  const std::set<std::string> only(o.units.begin(), o.units.end());
  std::vector<std::string> job_group;
  for (const auto& u : design.at("units")) {
    const std::string name = u.at("name");
    if (!only.empty() && !only.count(name)) continue;
    SynthGroup& g = group(name);
    const auto& e = u.at("estimated_resources");
    g.est_lut = e.at("lut");
    g.est_bram18 = e.at("bram18");
    g.est_dsp = e.at("dsp");
    g.est_uram = e.at("uram");
  }
  for (const auto& n : only) SQ_CHECK(group_of.count(n), "synth-rtl: --units names '" << n << "', which is no unit of the design");
  const bool all = only.empty();
  if (all) {
    const auto& e = design.at("estimated_resources");
    SynthGroup& c = group("width converters");
    c.est_lut = e.at("width_converters").at("lut");
    c.est_bram18 = e.at("width_converters").at("bram18");
    SynthGroup& f = group("FIFOs");
    f.est_lut = e.at("fifos").at("lut");
    f.est_bram18 = e.at("fifos").at("bram18");
  }
  for (const auto& b : design.at("blocks")) {
    if (!b.contains("ooc_module")) continue;
    const std::string g = b.contains("unit") ? b.at("unit").get<std::string>() : "width converters";
    if (!group_of.count(g)) continue;
    Job j;
    j.module = b.at("ooc_module");
    j.memories = b.at("memory_files").get<std::vector<std::string>>();
    // Multiplies in LUTs where the folding's resType says so.
    j.nodsp = b.contains("dsp") && !b.at("dsp").get<bool>();
    jobs.push_back(j);
    job_group.push_back(g);
    group(g).blocks.push_back(b.at("name"));
  }
  if (all)
    for (const auto& f : design.at("fifos")) {
      Job j;
      j.module = f.at("ooc_module");
      jobs.push_back(j);
      job_group.push_back("FIFOs");
      group("FIFOs").blocks.push_back(f.at("stream"));
    }

  // The wrapper's text, its memories and the script make the key; identical FIFOs
  // (same width and depth) share one run through their wrapper's body.
  const std::string ooc = read_text_file(join_path(rtl, "ooc.v"));
  auto body_of = [&](const std::string& module) {
    const size_t at = ooc.find("module " + module + " ");
    SQ_CHECK(at != std::string::npos, "synth-rtl: '" << rtl << "/ooc.v' has no module " << module << " (export again)");
    const size_t end = ooc.find("endmodule", at);
    std::string text = ooc.substr(at, end - at);
    return text.substr(text.find('\n'));  // without the name
  };
  std::string lib_text;
  for (const auto& f : lib_files) lib_text += read_text_file(join_path(rtl, f));
  for (Job& j : jobs) {
    std::string key = lib_text + body_of(j.module) + (j.nodsp ? "nodsp" : "");
    for (const auto& m : j.memories) key += read_text_file(join_path(rtl, m));
    j.key = fnv1a_hex(key).substr(0, 16);
    j.stat_path = join_path(rtl, "synth/" + j.key + ".stat");
  }

  std::atomic<size_t> next{0};
  std::mutex mu;
  std::string failure;
  auto worker = [&]() {
    for (size_t i; (i = next++) < jobs.size();) {
      Job& j = jobs[i];
      {
        std::lock_guard<std::mutex> lock(mu);
        if (!failure.empty()) return;
      }
      const int before = timed_out_before(j.stat_path);
      if (!file_exists(j.stat_path) && o.timeout_s > 0 && before >= o.timeout_s) {
        j.timed_out = true;  // no longer limit than the one it ran out of
        std::lock_guard<std::mutex> lock(mu);
        ++r.cached;
        continue;
      }
      if (!file_exists(j.stat_path)) {
        std::string read = "read_verilog -defer";
        for (const auto& f : lib_files) read += " " + f;
        read += " ooc.v";
        const std::string script = read + "; hierarchy -top " + j.module + "; synth_xilinx -family xcup -noiopad" +
                                   (j.nodsp ? " -nodsp" : "") + "; tee -q -o " + j.stat_path + ".tmp stat";
        const std::string log = join_path(rtl, "synth/" + j.key + ".log");
        const std::string limit =
            o.timeout_s > 0 ? "timeout --kill-after=10 " + std::to_string(o.timeout_s) + " " : std::string();
        const int status = std::system(("cd " + shell_quote(rtl) + " && " + limit + "yosys -q -p " + shell_quote(script) +
                                        " > " + shell_quote(log) + " 2>&1").c_str());
        const int rc = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
        if (o.timeout_s > 0 && (rc == 124 || rc == 137)) {
          write_file_atomic(j.stat_path.substr(0, j.stat_path.size() - 5) + ".timeout", std::to_string(o.timeout_s) + "\n");
          j.timed_out = true;
          std::lock_guard<std::mutex> lock(mu);
          ++r.runs;
          continue;
        }
        if (rc != 0 || !file_exists(j.stat_path + ".tmp")) {
          std::lock_guard<std::mutex> lock(mu);
          failure = "synth-rtl: Yosys failed on " + j.module + " (exit status " + std::to_string(rc) + "); see " + log;
          return;
        }
        fs::rename(j.stat_path + ".tmp", j.stat_path);
        std::lock_guard<std::mutex> lock(mu);
        ++r.runs;
      } else {
        std::lock_guard<std::mutex> lock(mu);
        ++r.cached;
      }
      j.cells = parse_yosys_stat(read_text_file(j.stat_path));
    }
  };
  std::vector<std::thread> pool;
  for (int t = 0; t < std::max(1, o.jobs); ++t) pool.emplace_back(worker);
  for (auto& t : pool) t.join();
  SQ_CHECK(failure.empty(), failure);
  r.timeout_s = o.timeout_s;
  for (size_t i = 0; i < jobs.size(); ++i) {
    if (jobs[i].timed_out) {
      group(job_group[i]).timed_out.push_back(jobs[i].module);
      ++r.timed_out;
    }
    group(job_group[i]).cells += jobs[i].cells;
  }
  for (const SynthGroup& g : r.groups) {
    r.total += g.cells;
    r.est_lut += g.est_lut;
    r.est_bram18 += g.est_bram18;
    r.est_dsp += g.est_dsp;
    r.est_uram += g.est_uram;
  }
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return r;
}

namespace {

nlohmann::json cells_json(const XilinxCells& c) {
  return {{"lut", c.luts()}, {"lut_logic", c.lut_logic}, {"lutram", c.lutram}, {"srl", c.srl}, {"ff", c.ff},
          {"carry", c.carry}, {"bram18", c.bram18}, {"dsp", c.dsp}, {"uram", c.uram}};
}

}  // namespace

nlohmann::json synth_report_json(const SynthReport& r) {
  nlohmann::json groups = nlohmann::json::array();
  for (const auto& g : r.groups)
    groups.push_back({{"name", g.name}, {"blocks", g.blocks}, {"yosys", cells_json(g.cells)}, {"timed_out", g.timed_out},
                      {"cost_model", {{"lut", g.est_lut}, {"bram18", g.est_bram18}, {"dsp", g.est_dsp}, {"uram", g.est_uram}}}});
  return {{"tool", r.yosys},
          {"flow", "synth_xilinx -family xcup -noiopad, each block out of context"},
          {"note", "an open-synthesis figure, not Vivado's"},
          {"total", {{"yosys", cells_json(r.total)},
                     {"cost_model", {{"lut", r.est_lut}, {"bram18", r.est_bram18}, {"dsp", r.est_dsp}, {"uram", r.est_uram}}}}},
          {"groups", groups},
          {"runs", r.runs},
          {"cached", r.cached},
          {"timeout_s", r.timeout_s},
          {"timed_out", r.timed_out},
          {"seconds", r.seconds}};
}

std::string synth_report_markdown(const SynthReport& r) {
  std::ostringstream out;
  char line[400];
  out << "# Open synthesis (Yosys)\n\n" << r.yosys
      << ", `synth_xilinx -family xcup`, every block and FIFO out of context. An open-synthesis figure, not Vivado's: "
         "no optimization across block boundaries, Yosys's own LUT packing and ROM mapping.\n\n"
         "| unit | LUT (logic / LUTRAM / SRL) | FF | CARRY | BRAM18 | DSP | cost model LUT | BRAM18 | DSP |\n"
         "|---|---|---|---|---|---|---|---|---|\n";
  auto row = [&](const std::string& name, const XilinxCells& c, double lut, double bram, double dsp) {
    std::snprintf(line, sizeof line, "| %s | %lld (%lld / %lld / %lld) | %lld | %lld | %lld | %lld | %.0f | %.0f | %.0f |\n",
                  name.c_str(), (long long)c.luts(), (long long)c.lut_logic, (long long)c.lutram, (long long)c.srl,
                  (long long)c.ff, (long long)c.carry, (long long)c.bram18, (long long)c.dsp, lut, bram, dsp);
    out << line;
  };
  for (const auto& g : r.groups)
    row(g.name + (g.timed_out.empty() ? "" : " (" + std::to_string(g.timed_out.size()) + " of " +
                                                  std::to_string(g.blocks.size()) + " blocks not mapped)"),
        g.cells, g.est_lut, g.est_bram18, g.est_dsp);
  row(r.timed_out ? "**total of the mapped blocks**" : "**total**", r.total, r.est_lut, r.est_bram18, r.est_dsp);
  const double lut_ratio = r.est_lut > 0 ? static_cast<double>(r.total.luts()) / r.est_lut : 0;
  std::snprintf(line, sizeof line, "\nYosys / cost model: LUT %.2fx, BRAM18 %lld vs %.0f, DSP %lld vs %.0f (%d Yosys runs, %d cached, %.0f s).\n",
                lut_ratio, (long long)r.total.bram18, r.est_bram18, (long long)r.total.dsp, r.est_dsp, r.runs, r.cached, r.seconds);
  out << line;
  if (r.timed_out) {
    out << "\n" << r.timed_out << " block(s) were not mapped within " << r.timeout_s
        << " s (--timeout), and are not in the totals (the cost model's figures are of every unit):";
    for (const auto& g : r.groups)
      for (const auto& m : g.timed_out) out << " `" << m << "`";
    out << ". Yosys 0.23 maps a distributed ROM (weights in LUTRAM) as LUT logic, which for large layers takes hours.\n";
  }
  return out.str();
}

}  // namespace sq
