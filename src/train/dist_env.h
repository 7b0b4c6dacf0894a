// Where a process stands in a data-parallel job, read as PyTorch's launchers set it:
//   torchrun:  RANK, WORLD_SIZE, LOCAL_RANK, LOCAL_WORLD_SIZE, MASTER_ADDR, MASTER_PORT;
//   SLURM srun: SLURM_PROCID, SLURM_NTASKS, SLURM_LOCALID, SLURM_NTASKS_PER_NODE
//              ("2" or "2(x3)"), and the master from the first
//              host of SLURM_JOB_NODELIST (or SLURM_NODELIST) unless MASTER_ADDR is set;
//              MASTER_PORT, else 29500.
// torchrun's variables win when both are present. Without either, a single process
// (world size 1): nothing changes. No torch here: train/distributed.h joins the group.
#pragma once

#include <string>

#include "util/env.h"

namespace sq {

struct DistEnv {
  int rank = 0, world_size = 1, local_rank = 0;
  int local_world_size = 1;  // processes on this node: they share its cores
  std::string master_addr = "127.0.0.1";
  int master_port = 29500;
  std::string launcher = "none";  // "none", "torchrun", "slurm"
  // torchrun's agent serves the store at MASTER_ADDR:MASTER_PORT itself
  // (TORCHELASTIC_USE_AGENT_STORE=True): every rank connects as a client, under the
  // prefix "/worker/attempt_<TORCHELASTIC_RESTART_COUNT>" as PyTorch's env:// does.
  bool agent_store = false;
  int restart_count = 0;
  bool distributed() const { return world_size > 1; }
};

// `lookup` returns a variable's value or nullptr (the process's environment by default).
// Errors name the variable, its value and what is allowed.
DistEnv read_dist_env(const EnvLookup& lookup = process_env);

// The local address this host uses to reach `host` (the routing table's choice, read by
// connecting a UDP socket; nothing is sent): the address Gloo binds to, so every rank
// advertises one its peers can reach, whatever the machine's hostname resolves to.
// Errors name the host and why it cannot be reached.
std::string local_address_towards(const std::string& host, int port);

// The first host of a SLURM node list: "node[01-04,07],gpu3" -> "node01", "a,b" -> "a".
std::string first_slurm_host(const std::string& nodelist);

}  // namespace sq
