#include "sensitivity/results.h"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <regex>
#include <set>
#include <sstream>

#include "util/error.h"
#include "util/fs.h"

namespace sq {

std::string Probe::str() const { return (kind == Kind::Weight ? "weight:" : "act:") + std::to_string(bits); }

Probe Probe::parse(const std::string& text) {
  static const std::regex form("(weight|act):([0-9]+)");
  std::smatch m;
  SQ_CHECK(std::regex_match(text, m, form),
           "--probe '" << text << "' is not a probe; allowed: weight:B (B = 1..8, 1 = binarized) or act:B (B = 2..8)");
  Probe p;
  p.kind = m[1] == "weight" ? Kind::Weight : Kind::Act;
  p.bits = std::stoi(m[2]);
  if (p.kind == Kind::Weight)
    SQ_CHECK(p.bits >= 1 && p.bits <= 8, "--probe '" << text << "': weight bits must be 1..8");
  else
    SQ_CHECK(p.bits >= 2 && p.bits <= 8, "--probe '" << text << "': activation bits must be 2..8");
  return p;
}

std::string SweepRow::key() const { return std::to_string(layer) + "|" + probe + "|" + base; }

nlohmann::json sweep_row_to_json(const SweepRow& r) {
  return {{"layer", r.layer},         {"name", r.name},   {"role", r.role},       {"params", r.params},
          {"macs", r.macs},           {"probe", r.probe}, {"base", r.base},       {"esa_score", r.esa_score},
          {"e_q_deg", r.e_q_deg},     {"e_t_m", r.e_t_m}, {"epochs", r.epochs},   {"seconds", r.seconds}};
}

SweepRow sweep_row_from_json(const nlohmann::json& j, const std::string& where) {
  SweepRow r;
  try {
    r.layer = j.at("layer");
    r.name = j.at("name");
    r.role = j.at("role");
    r.params = j.at("params");
    r.macs = j.at("macs");
    r.probe = j.at("probe");
    r.base = j.value("base", "int8");
    r.esa_score = j.at("esa_score");
    r.e_q_deg = j.at("e_q_deg");
    r.e_t_m = j.at("e_t_m");
    r.epochs = j.at("epochs");
    r.seconds = j.at("seconds");
  } catch (const nlohmann::json::exception& e) {
    SQ_FAIL(where << ": not a sweep row: " << e.what());
  }
  return r;
}

std::string results_path(const std::string& dir_or_file) {
  const std::string ext = ".jsonl";
  if (dir_or_file.size() > ext.size() && dir_or_file.compare(dir_or_file.size() - ext.size(), ext.size(), ext) == 0)
    return dir_or_file;
  return join_path(dir_or_file, "results.jsonl");
}

std::vector<SweepRow> read_sweep_results(const std::string& dir_or_file) {
  const std::string path = results_path(dir_or_file);
  std::vector<SweepRow> rows;
  std::ifstream in(path);
  if (!in) return rows;  // no finished run yet
  std::set<std::string> seen;
  std::string line;
  for (int n = 1; std::getline(in, line); ++n) {
    if (line.empty()) continue;
    const std::string where = path + ":" + std::to_string(n);
    try {
      SweepRow r = sweep_row_from_json(nlohmann::json::parse(line), where);
      if (seen.insert(r.key()).second) rows.push_back(r);
    } catch (const std::exception& e) {
      std::fprintf(stderr, "warning: %s: skipping an incomplete line (%s)\n", where.c_str(), e.what());
    }
  }
  return rows;
}

void append_sweep_result(const std::string& dir, const SweepRow& row) {
  const std::string path = results_path(dir);
  const int fd = ::open(path.c_str(), O_WRONLY | O_APPEND | O_CREAT, 0644);
  SQ_CHECK(fd >= 0, "cannot open '" << path << "' for appending");
  SQ_CHECK(::flock(fd, LOCK_EX) == 0, "cannot lock '" << path << "'");
  std::string line = sweep_row_to_json(row).dump() + "\n";
  // A writer killed mid-line left no newline: start on a fresh line.
  struct stat st {};
  if (::fstat(fd, &st) == 0 && st.st_size > 0) {
    const int rfd = ::open(path.c_str(), O_RDONLY);
    char last = '\n';
    if (rfd >= 0) {
      if (::pread(rfd, &last, 1, st.st_size - 1) != 1) last = '\n';
      ::close(rfd);
    }
    if (last != '\n') line = "\n" + line;
  }
  const ssize_t n = ::write(fd, line.data(), line.size());
  const bool ok = n == static_cast<ssize_t>(line.size()) && ::fsync(fd) == 0;
  ::flock(fd, LOCK_UN);
  ::close(fd);
  SQ_CHECK(ok, "cannot append to '" << path << "'");
}

void write_sweep_csv(const std::string& path, const std::vector<SweepRow>& rows) {
  std::ostringstream os;
  os << "layer,name,role,params,macs,probe,base,esa_score,e_q_deg,e_t_m,epochs,seconds\n";
  char num[160];
  for (const auto& r : rows) {
    std::snprintf(num, sizeof num, "%.6f,%.4f,%.4f,%d,%.1f", r.esa_score, r.e_q_deg, r.e_t_m, r.epochs, r.seconds);
    os << r.layer << ',' << r.name << ',' << r.role << ',' << r.params << ',' << r.macs << ',' << r.probe << ','
       << r.base << ',' << num << '\n';
  }
  write_file_atomic(path, os.str());
}

}  // namespace sq
