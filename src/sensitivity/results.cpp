#include "sensitivity/results.h"

#include <cmath>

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

#include "train/divergence.h"
#include "util/error.h"
#include "util/json_number.h"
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

const char* sweep_method_name(SweepMethod m) {
  switch (m) {
    case SweepMethod::Qat: return "qat";
    case SweepMethod::Ptq: return "ptq";
    case SweepMethod::PtqRaw: return "ptq-raw";
    case SweepMethod::Hessian: return "hessian";
    case SweepMethod::HessianInt8: return "hessian-int8";
  }
  return "?";
}

const std::vector<SweepMethod>& all_sweep_methods() {
  static const std::vector<SweepMethod> all{SweepMethod::Qat, SweepMethod::Ptq, SweepMethod::PtqRaw, SweepMethod::Hessian,
                                            SweepMethod::HessianInt8};
  return all;
}

bool predicts_loss(SweepMethod m) { return m == SweepMethod::Hessian || m == SweepMethod::HessianInt8; }
bool predicts_loss(const std::string& method_name) { return predicts_loss(parse_sweep_method(method_name)); }

SweepMethod parse_sweep_method(const std::string& text) {
  for (SweepMethod m : all_sweep_methods())
    if (text == sweep_method_name(m)) return m;
  SQ_FAIL("--method '" << text << "': allowed: qat (probe + QAT fine-tuning, the paper's), ptq (probe + batch-norm "
                                  "re-estimation, no training), ptq-raw (the probe without the re-estimation), hessian (HAWQ-V2 trace x quantization error), "
                                  "hessian-int8 (the trace on the int8 QAT model x the error batch norm cannot absorb)");
}

std::string SweepRow::key() const {
  return std::to_string(layer) + "|" + probe + "|" + base + "|" + method + "|" + std::to_string(repeat);
}

namespace {

// "1=0.5;2=0.25" <-> {1: 0.5, 2: 0.25}: the hessian rows' per-bit predictions in one CSV cell.
std::string deltas_cell(const std::map<int, double>& d) {
  std::string out;
  char num[48];
  for (const auto& [b, v] : d) {
    std::snprintf(num, sizeof num, "%d=%.9g", b, v);
    out += (out.empty() ? "" : ";") + std::string(num);
  }
  return out;
}

std::map<int, double> deltas_from_cell(const std::string& cell, const std::string& where) {
  std::map<int, double> d;
  std::stringstream ss(cell);
  for (std::string item; std::getline(ss, item, ';');) {
    const auto eq = item.find('=');
    try {
      SQ_CHECK(eq != std::string::npos, "");
      d[std::stoi(item.substr(0, eq))] = std::stod(item.substr(eq + 1));
    } catch (const std::exception&) {
      SQ_FAIL(where << ": predicted_delta '" << cell << "' is not bits=value;...");
    }
  }
  return d;
}

}  // namespace

nlohmann::json sweep_row_to_json(const SweepRow& r) {
  nlohmann::json j = {{"layer", r.layer},         {"name", r.name},         {"role", r.role},
                      {"params", r.params},       {"macs", r.macs},         {"probe", r.probe},
                      {"base", r.base},           {"method", r.method},     {"repeat", r.repeat},
                      {"esa_score", r.esa_score}, {"e_q_deg", r.e_q_deg},   {"e_t_m", r.e_t_m},
                      {"val_loss", r.val_loss},   {"epochs", r.epochs},     {"seconds", r.seconds}};
  if (!r.predicted_delta.empty()) {
    nlohmann::json d = nlohmann::json::object();
    for (const auto& [b, v] : r.predicted_delta) d[std::to_string(b)] = v;
    j["predicted_delta"] = d;
    j["delta_std"] = r.delta_std;
  }
  return j;
}

SweepRow sweep_row_from_json(const nlohmann::json& j, const std::string& where) {
  SweepRow r;
  try {
    r.layer = json_number<decltype(r.layer)>(j.at("layer"), where + ": 'layer'");
    r.name = j.at("name");
    r.role = j.at("role");
    r.params = json_number<decltype(r.params)>(j.at("params"), where + ": 'params'");
    r.macs = json_number<decltype(r.macs)>(j.at("macs"), where + ": 'macs'");
    r.probe = j.at("probe");
    r.base = j.value("base", "int8");
    r.method = j.value("method", "qat");  // rows written before the methods were qat
    parse_sweep_method(r.method);
    if (j.contains("repeat")) r.repeat = json_number<decltype(r.repeat)>(j.at("repeat"), where + ": 'repeat'");
    r.val_loss = j.value("val_loss", 0.0);
    r.delta_std = j.value("delta_std", 0.0);
    if (j.contains("predicted_delta"))
      for (const auto& item : j.at("predicted_delta").items()) r.predicted_delta[std::stoi(item.key())] = item.value();
    r.esa_score = json_number<double>(j.at("esa_score"), where + ": 'esa_score'");
    r.e_q_deg = json_number<double>(j.at("e_q_deg"), where + ": 'e_q_deg'");
    r.e_t_m = json_number<double>(j.at("e_t_m"), where + ": 'e_t_m'");
    r.epochs = json_number<decltype(r.epochs)>(j.at("epochs"), where + ": 'epochs'");
    r.seconds = json_number<double>(j.at("seconds"), where + ": 'seconds'");
  } catch (const nlohmann::json::exception& e) {
    SQ_FAIL(where << ": not a sweep row: " << e.what());
  } catch (const std::logic_error& e) {  // std::stoi: invalid_argument, out_of_range
    SQ_FAIL(where << ": not a sweep row: a predicted_delta key is not a bit width");
  }
  SQ_CHECK(std::isfinite(r.esa_score) && std::isfinite(r.e_q_deg) && std::isfinite(r.e_t_m),
           where << ": esa_score, e_q_deg and e_t_m must be finite numbers");
  return r;
}

namespace {

bool ends_with(const std::string& s, const std::string& ext) {
  return s.size() > ext.size() && s.compare(s.size() - ext.size(), ext.size(), ext) == 0;
}

const char* const kCsvColumns[] = {"layer",     "name",    "role",    "params",   "macs",
                                   "probe",     "base",    "method",  "repeat",   "esa_score",
                                   "e_q_deg",   "e_t_m",   "val_loss", "predicted_delta", "delta_std",
                                   "epochs",    "seconds"};

// The CSV by its header: the columns of every version (method .. delta_std came later).
std::vector<SweepRow> read_sweep_csv(const std::string& path) {
  std::ifstream in(path);
  SQ_CHECK(in, "cannot read '" << path << "'");
  auto split = [](const std::string& line) {
    std::vector<std::string> cells;
    std::stringstream ss(line);
    for (std::string c; std::getline(ss, c, ',');) cells.push_back(c);
    if (!line.empty() && line.back() == ',') cells.emplace_back();
    return cells;
  };
  std::string line;
  SQ_CHECK(std::getline(in, line), "'" << path << "' is empty (expected a header: layer,name,role,...)");
  const auto header = split(line);
  std::map<std::string, size_t> column;
  for (size_t i = 0; i < header.size(); ++i) column[header[i]] = i;
  for (const char* required : {"layer", "name", "role", "params", "macs", "probe", "esa_score", "e_q_deg", "e_t_m",
                               "epochs", "seconds"})
    SQ_CHECK(column.count(required), "'" << path << "': the header has no column '" << required << "'");
  std::vector<SweepRow> rows;
  std::set<std::string> seen;
  for (int n = 2; std::getline(in, line); ++n) {
    if (line.empty()) continue;
    const std::string where = path + ":" + std::to_string(n);
    const auto cells = split(line);
    SQ_CHECK(cells.size() == header.size(), where << ": " << cells.size() << " cells, the header has " << header.size());
    nlohmann::json j;
    for (const auto& [name, i] : column) {
      const std::string& cell = cells[i];
      if (name == "name" || name == "role" || name == "probe" || name == "base" || name == "method") {
        j[name] = cell;
      } else if (name == "predicted_delta") {
        if (!cell.empty()) {
          nlohmann::json d = nlohmann::json::object();
          for (const auto& [b, v] : deltas_from_cell(cell, where)) d[std::to_string(b)] = v;
          j[name] = d;
        }
      } else {
        size_t pos = 0;
        double v = 0;
        try {
          v = std::stod(cell, &pos);
        } catch (const std::exception&) {
          pos = 0;
        }
        SQ_CHECK(!cell.empty() && pos == cell.size(), where << ": column '" << name << "': '" << cell << "' is not a number");
        const bool integer = name == "layer" || name == "params" || name == "macs" || name == "repeat" || name == "epochs";
        if (integer) j[name] = static_cast<int64_t>(v);
        else j[name] = v;
      }
    }
    SweepRow r = sweep_row_from_json(j, where);
    if (seen.insert(r.key()).second) rows.push_back(r);
  }
  return rows;
}

}  // namespace

std::string results_path(const std::string& dir_or_file) {
  if (ends_with(dir_or_file, ".jsonl") || ends_with(dir_or_file, ".csv")) return dir_or_file;
  return join_path(dir_or_file, "results.jsonl");
}

std::vector<SweepRow> read_sweep_results(const std::string& dir_or_file) {
  const std::string path = results_path(dir_or_file);
  if (ends_with(path, ".csv")) return read_sweep_csv(path);
  std::vector<SweepRow> rows;
  std::ifstream in(path);
  if (!in) return rows;  // no finished run yet
  std::set<std::string> seen;
  std::string line;
  for (int n = 1; std::getline(in, line); ++n) {
    if (line.empty()) continue;
    const std::string where = path + ":" + std::to_string(n);
    // A line that is not JSON is what a writer killed mid-line leaves: skipped. A JSON
    // line that is not a row is an error (no kill writes one).
    const nlohmann::json j = nlohmann::json::parse(line, nullptr, false);
    if (j.is_discarded()) {
      std::fprintf(stderr, "warning: %s: skipping an incomplete line (not JSON)\n", where.c_str());
      continue;
    }
    SweepRow r = sweep_row_from_json(j, where);
    if (seen.insert(r.key()).second) rows.push_back(r);
  }
  return rows;
}

namespace {

// One JSON line appended under an exclusive lock (shards share the file), synced.
void append_json_line(const std::string& path, const nlohmann::json& j) {
  const int fd = ::open(path.c_str(), O_WRONLY | O_APPEND | O_CREAT, 0644);
  SQ_CHECK(fd >= 0, "cannot open '" << path << "' for appending");
  SQ_CHECK(::flock(fd, LOCK_EX) == 0, "cannot lock '" << path << "'");
  std::string line = j.dump() + "\n";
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

std::string diverged_path(const std::string& dir) { return join_path(dir, "diverged.jsonl"); }

}  // namespace

void append_sweep_result(const std::string& dir, const SweepRow& row) {
  append_json_line(results_path(dir), sweep_row_to_json(row));
}

std::string DivergedRun::text() const {
  const std::string what = row.is_baseline() ? "baseline " + row.base + " (repeat " + std::to_string(row.repeat) + ")"
                                             : "layer " + std::to_string(row.layer) + " (" + row.name + ") " + row.probe;
  return what + " " +
         diverged_text({{"epoch", epoch}, {"tensor", tensor}, {"retries", retries}}) + ": " + message;
}

void append_diverged_run(const std::string& dir, const DivergedRun& run) {
  append_json_line(diverged_path(dir),
                   {{"row", sweep_row_to_json(run.row)},
                    {"diverged", {{"epoch", run.epoch}, {"tensor", run.tensor}, {"retries", run.retries}, {"message", run.message}}}});
}

std::vector<DivergedRun> read_diverged_runs(const std::string& dir) {
  std::vector<DivergedRun> runs;
  const std::string path = diverged_path(dir);
  std::ifstream in(path);
  std::string line;
  for (int n = 1; std::getline(in, line); ++n) {
    const nlohmann::json j = nlohmann::json::parse(line, nullptr, false);
    if (line.empty() || j.is_discarded()) continue;  // a writer killed mid-line
    const std::string where = path + ":" + std::to_string(n);
    SQ_CHECK(j.contains("row") && j.contains("diverged"), where << ": not a diverged run (no 'row' or 'diverged')");
    DivergedRun r;
    r.row = sweep_row_from_json(j.at("row"), where);
    const nlohmann::json& d = j.at("diverged");
    r.epoch = d.value("epoch", 0);
    r.retries = d.value("retries", 0);
    r.tensor = d.value("tensor", std::string());
    r.message = d.value("message", std::string());
    runs.push_back(r);
  }
  return runs;
}

void write_sweep_csv(const std::string& path, const std::vector<SweepRow>& rows) {
  std::ostringstream os;
  for (const char* c : kCsvColumns) os << (c == kCsvColumns[0] ? "" : ",") << c;
  os << '\n';
  char num[200];
  for (const auto& r : rows) {
    os << r.layer << ',' << r.name << ',' << r.role << ',' << r.params << ',' << r.macs << ',' << r.probe << ','
       << r.base << ',' << r.method << ',' << r.repeat << ',';
    std::snprintf(num, sizeof num, "%.6f,%.4f,%.4f,%.6g,", r.esa_score, r.e_q_deg, r.e_t_m, r.val_loss);
    os << num << deltas_cell(r.predicted_delta);
    std::snprintf(num, sizeof num, ",%.6g,%d,%.1f", r.delta_std, r.epochs, r.seconds);
    os << num << '\n';
  }
  write_file_atomic(path, os.str());
}

}  // namespace sq
