#include "export/rtl/rtlsim.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <sstream>

#include "export/engine/code_files.h"
#include "export/formats/int_format.h"
#include "export/engine/int_graph_engine.h"
#include "export/rtl/codegen.h"
#include "util/checksum.h"
#include "util/error.h"
#include "util/fs.h"
#include "util/shell.h"
#include "util/strings.h"

namespace sq {

namespace fs = std::filesystem;

namespace {

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// Every FIFO's depth for this run, by stream.
std::map<std::string, int64_t> fifo_depths(const nlohmann::json& design, const RtlsimOptions& o) {
  std::map<std::string, int64_t> depth;
  for (const auto& f : design.at("fifos")) depth[f.at("stream")] = f.at("depth").get<int64_t>();
  std::map<std::string, int64_t> capacity;
  for (const auto& f : design.at("fifos")) capacity[f.at("stream")] = f.at("simulation_capacity").get<int64_t>();
  auto set = [&](const std::string& stream, int64_t d, const std::string& where) {
    SQ_CHECK(depth.count(stream), "rtlsim: " << where << " names FIFO '" << stream << "', which the design does not have "
                                             "(its FIFOs are in rtl/design.json \"fifos\")");
    SQ_CHECK(d >= 2 && d <= capacity.at(stream), "rtlsim: " << where << ": depth " << d << " of '" << stream
                                                 << "' is outside 2 .. " << capacity.at(stream)
                                                 << " (the simulation holds a frame of the stream)");
    depth[stream] = d;
  };
  if (o.size_fifos) {
    // As deep as the simulation build holds: a frame of the stream (nothing holds more).
    for (const auto& f : design.at("fifos")) depth[f.at("stream")] = f.at("simulation_capacity").get<int64_t>();
    return depth;
  }
  const std::string& spec = o.fifo_depths;
  if (spec.empty() || spec == "exported") return depth;
  if (spec.find_first_not_of("0123456789") == std::string::npos) {
    for (auto& [stream, d] : depth) set(stream, std::min<int64_t>(std::stoll(spec), capacity.at(stream)), "--fifo-depths " + spec);
    return depth;
  }
  if (spec.size() > 5 && spec.substr(spec.size() - 5) == ".json") {
    const nlohmann::json j = read_json_file(spec);
    SQ_CHECK(j.is_object(), "rtlsim: --fifo-depths '" << spec << "' is not a JSON object {\"STREAM\": depth}");
    for (const auto& [stream, d] : j.items()) {
      SQ_CHECK(d.is_number_integer(), "rtlsim: '" << spec << "': the depth of '" << stream << "' is not an integer");
      set(stream, d.get<int64_t>(), "'" + spec + "'");
    }
    return depth;
  }
  for (const std::string& item : split_list(spec)) {
    const size_t eq = item.find('=');
    SQ_CHECK(eq != std::string::npos && eq + 1 < item.size() &&
                 item.find_first_not_of("0123456789", eq + 1) == std::string::npos,
             "rtlsim: --fifo-depths item '" << item << "' is not STREAM=DEPTH; allowed: exported, a number, "
                                               "STREAM=DEPTH,... or a .json file");
    set(item.substr(0, eq), std::stoll(item.substr(eq + 1)), "--fifo-depths");
  }
  return depth;
}

// Verilates rtl/ into a build directory of its own (the sources' fingerprint names it);
// returns the executable. FIFO depths are set at run time.
std::string build_rtlsim(const std::string& rtl_dir, const std::string& build_root, const nlohmann::json& design, int jobs,
                         bool* rebuilt) {
  SQ_CHECK(program_on_path("verilator"), "rtlsim: Verilator is not installed (apt-get install verilator; "
                                         "scripts/setup-deps.sh installs it)");
  std::string sources, key;
  std::vector<std::string> files;
  for (const auto& s : design.at("sources")) files.push_back(s.get<std::string>());
  files.push_back("tb/rtlsim_main.cpp");
  files.push_back("tb/tb_config.h");
  for (const auto& f : files) {
    const std::string path = join_path(rtl_dir, f);
    SQ_CHECK(file_exists(path), "rtlsim: '" << path << "' is missing: rtl/ is incomplete (export --format rtl again)");
    key += f + "\n" + read_text_file(path);
  }
  const std::string id = fnv1a_hex(key).substr(0, 12);
  const std::string obj = fs::absolute(join_path(build_root, "obj_" + id)).string();
  const std::string exe = join_path(obj, "rtlsim"), stamp = join_path(obj, "built.stamp");
  if (rebuilt) *rebuilt = false;
  if (file_exists(exe) && file_exists(stamp)) return exe;
  fs::create_directories(obj);
  // Processes sharing a build directory build a design once: the others wait here and
  // find the stamp (released when the descriptor closes).
  const std::string lock_path = obj + ".lock";
  const int lock = ::open(lock_path.c_str(), O_CREAT | O_RDWR, 0644);
  SQ_CHECK(lock >= 0, "rtlsim: cannot open the lock file '" << lock_path << "'");
  struct Unlock {
    int fd;
    ~Unlock() { ::close(fd); }
  } unlock{lock};
  ::flock(lock, LOCK_EX);
  if (file_exists(exe) && file_exists(stamp)) return exe;
  const std::string log = join_path(obj, "build.log");
  std::string cmd = "cd " + shell_quote(rtl_dir) + " && verilator --cc --exe --build -j " + std::to_string(std::max(1, jobs)) +
                    " -Wno-fatal --x-assign fast --x-initial fast +define+SQ_MONITOR --top-module spacequant_top"
                    " -CFLAGS -O1 -CFLAGS " + shell_quote("-I" + fs::absolute(join_path(rtl_dir, "tb")).string()) +
                    " --Mdir " + shell_quote(obj) + " -o rtlsim";
  for (const auto& f : files)
    if (f.size() > 2 && f.substr(f.size() - 2) != ".h") cmd += " " + shell_quote(join_path(rtl_dir, f));
  run_logged(cmd, log, "rtlsim: verilating '" + rtl_dir + "'");
  SQ_CHECK(file_exists(exe), "rtlsim: Verilator made no '" << exe << "'; see " << log);
  write_file_atomic(stamp, id + "\n");
  if (rebuilt) *rebuilt = true;
  return exe;
}

// The named state of a deadlocked design.
std::string describe_deadlock(const RtlsimReport& r, int64_t stalled_for) {
  std::ostringstream m;
  m << "deadlock after " << r.cycles << " clocks: no handshake and no FIFO change for " << stalled_for << " clocks";
  std::vector<std::string> full, empty, in, out;
  for (const auto& f : r.fifos) {
    const std::string name = f.stream + " (" + f.from + " -> " + f.to + ", " + std::to_string(f.final_occupancy) + "/" +
                             std::to_string(f.depth) + ")";
    if (f.final_occupancy >= f.depth) full.push_back(name);
    else if (f.final_occupancy == 0) empty.push_back(f.stream);
  }
  for (const auto& b : r.blocks) {
    if (b.waiting_out) out.push_back(b.name);
    else if (b.waiting_in) in.push_back(b.name);
  }
  auto list = [&](const char* what, const std::vector<std::string>& v, size_t most) {
    m << "; " << what << " (" << v.size() << "): ";
    for (size_t i = 0; i < v.size() && i < most; ++i) m << (i ? ", " : "") << v[i];
    if (v.size() > most) m << ", ...";
    if (v.empty()) m << "none";
  };
  list("full FIFOs", full, 16);
  list("blocks waiting for room", out, 8);
  list("blocks waiting for input", in, 8);
  list("empty FIFOs", empty, 6);
  return m.str();
}

}  // namespace

RtlsimReport run_rtlsim(const RtlsimOptions& o, const std::vector<std::vector<float>>& images) {
  // Absolute: the simulator runs in rtl/ (for $readmemh), so relative paths would break.
  const std::string rtl_dir = fs::absolute(join_path(o.export_dir, "rtl")).string();
  const std::string int_dir = join_path(o.export_dir, "int");
  const std::string design_path = join_path(rtl_dir, "design.json");
  SQ_CHECK(file_exists(design_path), "rtlsim: '" << design_path << "' is missing: export with --format rtl first");
  const std::string graph_path = join_path(int_dir, "graph.json");
  SQ_CHECK(file_exists(graph_path), "rtlsim: '" << graph_path << "' is missing: rtlsim compares with the export's "
                                                   "integer graph (export --format rtl writes it too)");
  const nlohmann::json design = read_json_file(design_path);
  SQ_CHECK(design.value("format", "") == "spacequant.rtl/1", "rtlsim: '" << design_path << "' is not a spacequant.rtl/1 design");
  const std::string fingerprint = fnv1a_hex(read_text_file(graph_path));
  SQ_CHECK(design.value("int_graph_fnv1a", "") == fingerprint,
           "rtlsim: '" << rtl_dir << "' is stale: it was generated from another integer graph than '" << graph_path
                       << "' (export --format rtl again)");
  SQ_CHECK(design.value("library_fnv1a", "") == rtl_library_fingerprint(),
           "rtlsim: '" << rtl_dir << "' was written by another version of spacequant's RTL library (export --format rtl "
                          "again)");
  SQ_CHECK(!images.empty(), "rtlsim: no images to simulate");
  const IntGraphEngine engine(read_int_graph(int_dir));

  RtlsimReport r;
  r.backpressure = o.backpressure;
  r.bubbles = o.bubbles;
  r.fifo_depths = o.size_fifos ? "sizing (a frame deep)" : o.fifo_depths;
  SQ_CHECK(o.backpressure >= 0 && o.backpressure < 1, "rtlsim: --backpressure " << o.backpressure << " is outside [0, 1)");
  SQ_CHECK(o.bubbles >= 0 && o.bubbles < 1, "rtlsim: --bubbles " << o.bubbles << " is outside [0, 1)");
  const std::map<std::string, int64_t> depths = fifo_depths(design, o);
  const std::string build_root = o.build_dir.empty() ? join_path(rtl_dir, "build") : o.build_dir;
  auto t0 = std::chrono::steady_clock::now();
  r.executable = build_rtlsim(fs::absolute(rtl_dir).string(), build_root, design, o.jobs, &r.rebuilt);
  r.build_seconds = seconds_since(t0);

  const std::vector<int32_t> input = input_codes(engine, images, "rtlsim");
  // The run's files belong to this export (a build directory may be shared).
  const std::string run_dir = join_path(rtl_dir, "run");
  fs::create_directories(run_dir);
  const std::string in_path = join_path(run_dir, "input.bin"), out_path = join_path(run_dir, "output.bin");
  const std::string report_path = join_path(run_dir, "report.json"), log = join_path(run_dir, "rtlsim.log");
  fs::remove(out_path);
  fs::remove(report_path);
  write_codes(in_path, input);
  const std::string depths_path = join_path(run_dir, "fifo_depths.txt");
  {
    std::string text;
    for (const auto& f : design.at("fifos")) text += std::to_string(depths.at(f.at("stream").get<std::string>())) + "\n";
    write_file_atomic(depths_path, text);
  }
  r.clock_mhz = design.at("clock_mhz");
  r.estimated_cycles = design.at("estimated_cycles_per_frame");
  r.estimated_bottleneck = design.at("bottleneck");
  const uint64_t stall_limit = o.stall_limit ? o.stall_limit : 4 * static_cast<uint64_t>(r.estimated_cycles) + 10000;
  char args[160];
  std::snprintf(args, sizeof args, " %.6f %.6f %llu %llu", o.backpressure, o.bubbles, (unsigned long long)o.seed,
                (unsigned long long)stall_limit);
  // $readmemh reads mem/ relative to the working directory: rtl/.
  const std::string cmd = "cd " + shell_quote(fs::absolute(rtl_dir).string()) + " && " + shell_quote(r.executable) + " " +
                          shell_quote(in_path) + " " + shell_quote(out_path) + " " + shell_quote(report_path) + args + " " +
                          shell_quote(depths_path);
  t0 = std::chrono::steady_clock::now();
  const int status = std::system((cmd + " > " + shell_quote(log) + " 2>&1").c_str());
  r.run_seconds = seconds_since(t0);
  const int rc = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  SQ_CHECK((rc == 0 || rc == 4) && file_exists(report_path),
           "rtlsim: '" << r.executable << "' failed (exit status " << rc << "): " << read_text_file(log));
  const nlohmann::json rep = read_json_file(report_path);
  r.frames = static_cast<int>(images.size());
  r.cycles = rep.at("cycles");
  r.tlast_errors = rep.at("tlast_errors");
  r.deadlock = rep.at("deadlock");
  const auto first_in = rep.at("first_input_cycle").get<std::vector<int64_t>>();
  const auto last_out = rep.at("last_output_cycle").get<std::vector<int64_t>>();
  if (!r.deadlock) {
    r.latency_cycles = last_out.at(0) - first_in.at(0) + 1;
    if (last_out.size() >= 2) r.interval_cycles = last_out.back() - last_out[last_out.size() - 2];
    const int64_t per_frame = r.interval_cycles ? r.interval_cycles : r.latency_cycles;
    r.fps = r.clock_mhz * 1e6 / static_cast<double>(per_frame);
  }
  const double sim_seconds = rep.at("seconds");
  r.cycles_per_second = sim_seconds > 0 ? static_cast<double>(r.cycles) / sim_seconds : 0;
  const auto fmax = rep.at("fifo_max").get<std::vector<int64_t>>(), fnow = rep.at("fifo_now").get<std::vector<int64_t>>();
  size_t k = 0;
  for (const auto& f : design.at("fifos")) {
    RtlsimFifo x;
    x.stream = f.at("stream");
    x.from = f.at("from");
    x.to = f.at("to");
    x.estimated_depth = f.at("depth");
    x.depth = depths.at(x.stream);
    x.max_occupancy = fmax.at(k);
    x.final_occupancy = fnow.at(k);
    r.fifos.push_back(x);
    ++k;
  }
  const auto sin = rep.at("stall_in").get<std::vector<int64_t>>(), sout = rep.at("stall_out").get<std::vector<int64_t>>();
  const auto win = rep.at("stall_in_now").get<std::vector<int>>(), wout = rep.at("stall_out_now").get<std::vector<int>>();
  const auto fin = rep.at("stall_in_last_frame").get<std::vector<int64_t>>();
  const auto fout = rep.at("stall_out_last_frame").get<std::vector<int64_t>>();
  int64_t least = -1;
  for (const auto& b : design.at("blocks")) {
    const int i = b.at("monitor_stall_index");
    if (i < 0) continue;
    RtlsimBlock x;
    x.name = b.at("name");
    x.kind = b.at("kind");
    x.stall_in = sin.at(i);
    x.stall_out = sout.at(i);
    x.frame_stall_in = fin.at(i);
    x.frame_stall_out = fout.at(i);
    x.waiting_in = win.at(i) != 0;
    x.waiting_out = wout.at(i) != 0;
    if (least < 0 || x.frame_stall_in + x.frame_stall_out < least) {
      least = x.frame_stall_in + x.frame_stall_out;
      r.measured_bottleneck = x.name;
    }
    r.blocks.push_back(x);
  }
  if (r.deadlock) {
    r.deadlock_detail = describe_deadlock(r, rep.at("stalled_for"));
    return r;
  }

  const Value& out = engine.output();
  const size_t out_size = static_cast<size_t>(out.shape[0] * out.shape[1] * out.shape[2]);
  r.output_codes = read_codes(out_path, out_size * images.size());
  r.output_shape = out.shape;
  const CodeComparison c = compare_with_engine(engine, images, r.output_codes, "rtlsim");
  r.codes = c.codes;
  r.mismatches = c.mismatches;
  r.first_mismatches = c.first_mismatches;
  return r;
}

nlohmann::json rtl_fifo_depths(const RtlsimReport& r) {
  nlohmann::json j = nlohmann::json::object();
  for (const auto& f : r.fifos) j[f.stream] = std::max<int64_t>(f.max_occupancy, 2);
  return j;
}

nlohmann::json rtlsim_report_json(const RtlsimReport& r) {
  nlohmann::json fifos = nlohmann::json::array(), blocks = nlohmann::json::array();
  for (const auto& f : r.fifos)
    fifos.push_back({{"stream", f.stream}, {"from", f.from}, {"to", f.to}, {"depth", f.depth},
                     {"exported_depth", f.estimated_depth}, {"max_occupancy", f.max_occupancy},
                     {"final_occupancy", f.final_occupancy}});
  for (const auto& b : r.blocks)
    blocks.push_back({{"name", b.name}, {"kind", b.kind}, {"stall_in_cycles", b.stall_in}, {"stall_out_cycles", b.stall_out},
                      {"last_frame_stall_in_cycles", b.frame_stall_in}, {"last_frame_stall_out_cycles", b.frame_stall_out}});
  return {{"bit_exact", r.bit_exact()},
          {"frames", r.frames},
          {"codes", r.codes},
          {"mismatches", r.mismatches},
          {"first_mismatches", r.first_mismatches},
          {"tlast_errors", r.tlast_errors},
          {"deadlock", r.deadlock},
          {"deadlock_detail", r.deadlock_detail},
          {"cycles", r.cycles},
          {"latency_cycles", r.latency_cycles},
          {"interval_cycles", r.interval_cycles},
          {"clock_mhz", r.clock_mhz},
          {"fps", r.fps},
          {"estimated_cycles_per_frame", r.estimated_cycles},
          {"estimated_bottleneck", r.estimated_bottleneck},
          {"measured_bottleneck", r.measured_bottleneck},
          {"estimated_fps", r.estimated_cycles ? r.clock_mhz * 1e6 / static_cast<double>(r.estimated_cycles) : 0.0},
          {"cycles_per_second", r.cycles_per_second},
          {"backpressure", r.backpressure},
          {"bubbles", r.bubbles},
          {"fifo_depths", r.fifo_depths},
          {"executable", r.executable},
          {"rebuilt", r.rebuilt},
          {"build_seconds", r.build_seconds},
          {"run_seconds", r.run_seconds},
          {"fifos", fifos},
          {"blocks", blocks}};
}

std::string rtlsim_report_text(const RtlsimReport& r) {
  std::ostringstream out;
  char line[400];
  if (r.deadlock) return "DEADLOCK: " + r.deadlock_detail + "\n";
  out << "| FIFO | from | to | exported depth (FIFO sizing) | depth in this run | highest occupancy |\n"
         "|---|---|---|---|---|---|\n";
  int deeper = 0, full = 0;
  std::string most;
  int64_t most_extra = 0;
  for (const auto& f : r.fifos) {
    std::snprintf(line, sizeof line, "| %s | %s | %s | %lld | %lld | %lld |\n", f.stream.c_str(), f.from.c_str(),
                  f.to.c_str(), static_cast<long long>(f.estimated_depth), static_cast<long long>(f.depth),
                  static_cast<long long>(f.max_occupancy));
    out << line;
    full += f.max_occupancy >= f.depth;
    if (f.max_occupancy > f.estimated_depth) {
      ++deeper;
      if (f.max_occupancy - f.estimated_depth > most_extra) most_extra = f.max_occupancy - f.estimated_depth, most = f.stream;
    }
  }
  std::snprintf(line, sizeof line, "\n%d of %zu FIFOs reached their depth; %d held more than the exported depth%s%s%s\n",
                full, r.fifos.size(), deeper, deeper ? " (most: " : "", most.c_str(),
                deeper ? (", +" + std::to_string(most_extra) + " words)").c_str() : "");
  out << line;
  const double est_fps = r.estimated_cycles ? r.clock_mhz * 1e6 / static_cast<double>(r.estimated_cycles) : 0;
  std::snprintf(line, sizeof line,
                "\n%d frames, %lld clocks (%.0f simulated clocks/s): first-frame latency %lld clocks, frame interval %lld "
                "clocks -> %.1f FPS at %.1f MHz (the folding estimates %lld clocks, %.1f FPS, bottleneck %s; stalled least: %s)\n"
                "%lld output codes: %lld differ from the integer engine, %lld TLAST errors -> %s\n",
                r.frames, static_cast<long long>(r.cycles), r.cycles_per_second, static_cast<long long>(r.latency_cycles),
                static_cast<long long>(r.interval_cycles), r.fps, r.clock_mhz, static_cast<long long>(r.estimated_cycles),
                est_fps, r.estimated_bottleneck.c_str(), r.measured_bottleneck.c_str(), static_cast<long long>(r.codes),
                static_cast<long long>(r.mismatches), static_cast<long long>(r.tlast_errors),
                r.bit_exact() ? "BIT-EXACT" : "MISMATCH");
  out << line;
  for (const auto& m : r.first_mismatches) out << "  " << m << "\n";
  return out.str();
}

}  // namespace sq
