// Launching ranks of the real CLI for the data-parallel tests: in the background, with
// a launcher's variables, optionally inside a network namespace (a command prefix such
// as "ip netns exec NS"), each with its own log.
#pragma once

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <regex>
#include <string>
#include <thread>
#include <vector>

#include "support/test_support.h"
#include "support/tiny_dataset.h"
#include "util/fs.h"

namespace sq::test::dp {

using Clock = std::chrono::steady_clock;

inline std::string tmp(const std::string& name) {
  return (std::filesystem::temp_directory_path() / ("sq_dp_" + name + "_" + std::to_string(::getpid()))).string();
}

// A port per test process and call, away from torchrun's 29500.
inline int next_port() {
  static int k = 0;
  return 20000 + static_cast<int>((::getpid() * 37 + 11 * k++) % 20000);
}

// The tiny Float32 run every test shares: width 0.25, 48x64, 4 bins, no augmentation
// and no dropout (neither would change the comparison, but they keep it plain).
inline std::string train_args(const std::string& out, int batch, int epochs) {
  return "train --data " + tiny_dataset() + " --out " + out + " --width-mult 0.25 --ori-bins 4" +
         " --image-size 48x64 --batch " + std::to_string(batch) + " --epochs " + std::to_string(epochs) +
         " --milestones 0.8 --no-augment --dropout 0 --threads 1 --workers 1 --force";
}

// `[PREFIX] sh -c "ENV... spacequant ARGS > LOG 2>&1"` in the background.
inline pid_t spawn(const std::string& env, const std::string& args, const std::string& log,
                   const std::string& prefix = "") {
  const std::string cmd = "exec " + prefix + (prefix.empty() ? "" : " ") + "env " + env + " " + SPACEQUANT_CLI_PATH +
                          " " + args + " > " + log + " 2>&1";
  const pid_t pid = ::fork();
  if (pid == 0) {
    ::execl("/bin/sh", "sh", "-c", cmd.c_str(), static_cast<char*>(nullptr));
    ::_exit(127);
  }
  return pid;
}

// Exit code, or -1 after `timeout_s` (the process is then killed).
inline int wait_for(pid_t pid, int timeout_s) {
  const auto t0 = Clock::now();
  for (;;) {
    int status = 0;
    if (::waitpid(pid, &status, WNOHANG) == pid) return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    if (Clock::now() - t0 > std::chrono::seconds(timeout_s)) {
      ::kill(pid, SIGKILL);
      ::waitpid(pid, &status, 0);
      return -1;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
}

// Waits up to `timeout_s` for a file to appear.
inline bool wait_for_file(const std::string& path, int timeout_s) {
  const auto t0 = Clock::now();
  while (!std::filesystem::exists(path) && Clock::now() - t0 < std::chrono::seconds(timeout_s))
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  return std::filesystem::exists(path);
}

inline std::string torchrun_env(int rank, int world, int port, const std::string& master = "127.0.0.1") {
  return "RANK=" + std::to_string(rank) + " WORLD_SIZE=" + std::to_string(world) + " LOCAL_RANK=" +
         std::to_string(rank) + " MASTER_ADDR=" + master + " MASTER_PORT=" + std::to_string(port);
}

struct Job {
  std::vector<int> rc;
  std::vector<std::string> logs;
};

// Both ranks of one job; each rank's arguments from `args(rank)`, its variables from
// `env(rank, port)` (torchrun's on the loopback by default), its command prefix from
// `prefix(rank)`.
inline Job run_ranks(const std::function<std::string(int)>& args, const std::string& tag, int timeout_s = 300,
                     const std::function<std::string(int, int)>& env = {},
                     const std::function<std::string(int)>& prefix = {}) {
  const int port = next_port();
  std::vector<pid_t> pids;
  Job job;
  for (int r = 0; r < 2; ++r) {
    job.logs.push_back(tmp(tag + "_rank" + std::to_string(r) + ".log"));
    pids.push_back(spawn(env ? env(r, port) : torchrun_env(r, 2, port), args(r), job.logs.back(), prefix ? prefix(r) : ""));
  }
  for (pid_t p : pids) job.rc.push_back(wait_for(p, timeout_s));
  return job;
}

inline std::string log_of(const Job& j, int r) { return read_text_file(j.logs[r]); }

// The 16-hex-digit fingerprints a rank prints after `what` ("parameters", "quantizer scales").
inline std::vector<std::string> fingerprints(const std::string& log, const std::string& what) {
  std::vector<std::string> out;
  const std::regex re(what + " ([0-9a-f]{16})");
  for (std::sregex_iterator it(log.begin(), log.end(), re), end; it != end; ++it) out.push_back((*it)[1]);
  return out;
}

inline std::string hex(uint64_t v) {
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(v));
  return buf;
}

}  // namespace sq::test::dp
