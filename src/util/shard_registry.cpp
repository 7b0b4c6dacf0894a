#include "util/shard_registry.h"

#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "util/cpus.h"
#include "util/fs.h"

namespace fs = std::filesystem;

namespace sq {

namespace {

std::string host_name() {
  char buf[256] = {0};
  if (::gethostname(buf, sizeof buf - 1) != 0) return "localhost";
  return buf;
}

// Field 22 of /proc/<pid>/stat: when the process started, in clock ticks since boot.
// With the pid it names one process: a recycled pid has a later start.
long long start_time(long pid) {
  const std::string stat = read_text_file_or_empty("/proc/" + std::to_string(pid) + "/stat");
  const size_t close = stat.rfind(')');  // the command name may hold spaces
  if (close == std::string::npos) return -1;
  std::istringstream rest(stat.substr(close + 2));
  std::string field;
  for (int i = 3; i <= 22 && rest >> field; ++i)
    if (i == 22) return std::stoll(field);
  return -1;
}

bool alive(long pid, long long started) {
  if (::kill(static_cast<pid_t>(pid), 0) != 0 && errno != EPERM) return false;
  return start_time(pid) == started;
}

}  // namespace

ShardRegistry::ShardRegistry(std::string dir) : dir_(std::move(dir)) {
  fs::create_directories(dir_);
  const std::string host = host_name();
  const long pid = ::getpid();
  file_ = (fs::path(dir_) / (host + "." + std::to_string(pid) + ".json")).string();
  write_json_atomic(file_, {{"host", host}, {"pid", pid}, {"start_time", start_time(pid)}, {"cpus", affinity_cpu_list()}});
}

ShardRegistry::~ShardRegistry() {
  std::error_code ec;
  fs::remove(file_, ec);
  fs::remove(dir_, ec);  // only when it is empty: the last one out
}

int ShardRegistry::sharers() const {
  const std::string host = host_name();
  const std::vector<int> mine = affinity_cpu_list();
  const std::set<int> my_cpus(mine.begin(), mine.end());
  int n = 1;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir_, ec)) {
    const std::string path = e.path().string();
    if (path == file_ || e.path().extension() != ".json") continue;
    try {
      const nlohmann::json j = nlohmann::json::parse(read_text_file(path));
      if (j.at("host").get<std::string>() != host) continue;  // another node on a shared file system
      if (!alive(j.at("pid").get<long>(), j.at("start_time").get<long long>())) {
        fs::remove(path, ec);
        continue;
      }
      const auto cpus = j.at("cpus").get<std::vector<int>>();
      if (std::any_of(cpus.begin(), cpus.end(), [&](int c) { return my_cpus.count(c) > 0; })) ++n;
    } catch (const std::exception&) {
      // A file being written or one that is not ours: it does not count.
    }
  }
  return n;
}

}  // namespace sq
