#include "train/dist_env.h"

#include <cstdlib>

#include "util/error.h"

namespace sq {

namespace {

int int_var(const EnvLookup& lookup, const char* name, int lo, int hi, int fallback) {
  const char* v = lookup(name);
  if (!v) return fallback;
  const std::string s = v;
  size_t pos = 0;
  long value = -1;
  try {
    value = std::stol(s, &pos);
  } catch (const std::exception&) {
    pos = 0;
  }
  SQ_CHECK(!s.empty() && pos == s.size() && value >= lo && value <= hi,
           "environment variable " << name << "='" << s << "' is not an integer in " << lo << ".." << hi);
  return static_cast<int>(value);
}

}  // namespace

std::string first_slurm_host(const std::string& nodelist) {
  // The first entry ends at a comma outside brackets.
  size_t end = 0;
  int depth = 0;
  for (; end < nodelist.size(); ++end) {
    if (nodelist[end] == '[') ++depth;
    if (nodelist[end] == ']') --depth;
    if (nodelist[end] == ',' && depth == 0) break;
  }
  const std::string first = nodelist.substr(0, end);
  SQ_CHECK(!first.empty() && depth == 0, "SLURM node list '" << nodelist << "' has no first host");
  const size_t open = first.find('[');
  if (open == std::string::npos) return first;
  const size_t close = first.find(']', open);
  SQ_CHECK(close != std::string::npos && close > open + 1, "SLURM node list '" << nodelist << "': bad range");
  // "01-04,07" -> "01": the first number keeps its zero padding.
  const std::string range = first.substr(open + 1, close - open - 1);
  const size_t stop = range.find_first_of("-,");
  return first.substr(0, open) + range.substr(0, stop) + first.substr(close + 1);
}

DistEnv read_dist_env(const EnvLookup& lookup) {
  DistEnv e;
  const bool torchrun = lookup("WORLD_SIZE") != nullptr || lookup("RANK") != nullptr;
  const bool slurm = !torchrun && lookup("SLURM_NTASKS") != nullptr && lookup("SLURM_PROCID") != nullptr;
  if (torchrun) {
    SQ_CHECK(lookup("WORLD_SIZE") && lookup("RANK"), "torchrun environment: RANK and WORLD_SIZE must both be set");
    e.launcher = "torchrun";
    e.world_size = int_var(lookup, "WORLD_SIZE", 1, 1 << 20, 1);
    e.rank = int_var(lookup, "RANK", 0, e.world_size - 1, 0);
    e.local_rank = int_var(lookup, "LOCAL_RANK", 0, e.world_size - 1, e.rank);
    e.local_world_size = int_var(lookup, "LOCAL_WORLD_SIZE", 1, e.world_size, e.world_size);
    const char* agent = lookup("TORCHELASTIC_USE_AGENT_STORE");
    e.agent_store = agent && std::string(agent) == "True";
    e.restart_count = int_var(lookup, "TORCHELASTIC_RESTART_COUNT", 0, 1 << 20, 0);
  } else if (slurm) {
    e.launcher = "slurm";
    e.world_size = int_var(lookup, "SLURM_NTASKS", 1, 1 << 20, 1);
    e.rank = int_var(lookup, "SLURM_PROCID", 0, e.world_size - 1, 0);
    e.local_rank = int_var(lookup, "SLURM_LOCALID", 0, e.world_size - 1, 0);
    if (const char* per_node = lookup("SLURM_NTASKS_PER_NODE")) {
      // "2" or "2(x3)" (2 tasks on each of 3 nodes) or "2(x3),1": this node's count first.
      const std::string first = std::string(per_node).substr(0, std::string(per_node).find_first_of("(,"));
      const char* name = "SLURM_NTASKS_PER_NODE";
      e.local_world_size = int_var([&](const char*) { return first.c_str(); }, name, 1, e.world_size, 1);
    }
    const char* nodes = lookup("SLURM_JOB_NODELIST") ? lookup("SLURM_JOB_NODELIST") : lookup("SLURM_NODELIST");
    if (nodes) e.master_addr = first_slurm_host(nodes);
  } else {
    return e;
  }
  if (const char* addr = lookup("MASTER_ADDR")) {
    SQ_CHECK(*addr, "environment variable MASTER_ADDR is empty");
    e.master_addr = addr;
  }
  e.master_port = int_var(lookup, "MASTER_PORT", 1, 65535, 29500);
  return e;
}

}  // namespace sq
