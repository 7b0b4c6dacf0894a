// Processes that share one node's CPUs with no scheduler dividing them: `sensitivity run
// --shard i/n` tasks started together on a node (by hand, or packed by a SLURM array
// without a cpuset per task). Each registers DIR/<host>.<pid>.json with its affinity
// mask; sharers() counts the live registrations on this host whose masks overlap this
// process's (tasks in disjoint cpusets do not share), so each takes its share of the
// CPUs, and more again when a neighbour finishes. A killed process's file is stale:
// its pid is gone (or belongs to a newer process), and it is removed on sight.
#pragma once

#include <string>

namespace sq {

class ShardRegistry {
 public:
  explicit ShardRegistry(std::string dir);  // registers this process (creates DIR)
  ~ShardRegistry();                         // removes its registration
  ShardRegistry(const ShardRegistry&) = delete;
  ShardRegistry& operator=(const ShardRegistry&) = delete;

  int sharers() const;  // >= 1: this process and the live ones beside it
  const std::string& file() const { return file_; }

 private:
  std::string dir_, file_;
};

}  // namespace sq
