#include "train/dist_env.h"

#include <arpa/inet.h>
#include <netdb.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <vector>

#include "util/error.h"

namespace sq {

std::string local_address_towards(const std::string& host, int port) {
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_DGRAM;
  addrinfo* found = nullptr;
  const int rc = ::getaddrinfo(host.c_str(), std::to_string(port).c_str(), &hints, &found);
  SQ_CHECK(rc == 0 && found, "data parallel: the master address '" << host << "' does not resolve ("
                                                                   << ::gai_strerror(rc)
                                                                   << "); check MASTER_ADDR or SLURM_JOB_NODELIST");
  std::string error = "no address";
  // IPv4 first: "localhost" often lists ::1 first, and IPv4 is what the peers expect.
  std::vector<addrinfo*> order;
  for (int pass = 0; pass < 2; ++pass)
    for (addrinfo* a = found; a; a = a->ai_next)
      if ((a->ai_family == AF_INET) == (pass == 0)) order.push_back(a);
  for (addrinfo* a : order) {
    const int fd = ::socket(a->ai_family, SOCK_DGRAM, 0);
    if (fd < 0) continue;
    sockaddr_storage local{};
    socklen_t len = sizeof local;
    if (::connect(fd, a->ai_addr, a->ai_addrlen) == 0 &&
        ::getsockname(fd, reinterpret_cast<sockaddr*>(&local), &len) == 0) {
      ::close(fd);
      ::freeaddrinfo(found);
      char text[INET6_ADDRSTRLEN] = {0};
      const void* where = local.ss_family == AF_INET6
                              ? static_cast<const void*>(&reinterpret_cast<sockaddr_in6*>(&local)->sin6_addr)
                              : static_cast<const void*>(&reinterpret_cast<sockaddr_in*>(&local)->sin_addr);
      ::inet_ntop(local.ss_family, where, text, sizeof text);
      return text;
    }
    error = std::strerror(errno);
    ::close(fd);
  }
  ::freeaddrinfo(found);
  SQ_FAIL("data parallel: no route from this host to the master '" << host << "' (" << error
                                                                   << "); check MASTER_ADDR or SLURM_JOB_NODELIST");
}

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
    e.world_size = env_int(lookup, "WORLD_SIZE", 1, 1 << 20, 1);
    e.rank = env_int(lookup, "RANK", 0, e.world_size - 1, 0);
    e.local_rank = env_int(lookup, "LOCAL_RANK", 0, e.world_size - 1, e.rank);
    e.local_world_size = env_int(lookup, "LOCAL_WORLD_SIZE", 1, e.world_size, e.world_size);
    const char* agent = lookup("TORCHELASTIC_USE_AGENT_STORE");
    e.agent_store = agent && std::string(agent) == "True";
    e.restart_count = env_int(lookup, "TORCHELASTIC_RESTART_COUNT", 0, 1 << 20, 0);
  } else if (slurm) {
    e.launcher = "slurm";
    e.world_size = env_int(lookup, "SLURM_NTASKS", 1, 1 << 20, 1);
    e.rank = env_int(lookup, "SLURM_PROCID", 0, e.world_size - 1, 0);
    e.local_rank = env_int(lookup, "SLURM_LOCALID", 0, e.world_size - 1, 0);
    if (const char* per_node = lookup("SLURM_NTASKS_PER_NODE")) {
      // "2" or "2(x3)" (2 tasks on each of 3 nodes) or "2(x3),1": this node's count first.
      const std::string first = std::string(per_node).substr(0, std::string(per_node).find_first_of("(,"));
      const char* name = "SLURM_NTASKS_PER_NODE";
      e.local_world_size = env_int([&](const char*) { return first.c_str(); }, name, 1, e.world_size, 1);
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
  e.master_port = env_int(lookup, "MASTER_PORT", 1, 65535, 29500);
  return e;
}

}  // namespace sq
