// Helpers shared by every test executable: running a shell command or the CLI, and
// catching the message of an expected sq::Error.
#pragma once

#include <gtest/gtest.h>
#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <functional>
#include <string>

#include "util/error.h"

namespace sq::test {

struct RunResult {
  int rc = -1;
  std::string output;  // stdout and stderr together
};

inline RunResult run_shell(const std::string& cmd) {
  RunResult r;
  FILE* p = ::popen((cmd + " 2>&1").c_str(), "r");
  if (!p) return r;
  std::array<char, 4096> buf;
  size_t n;
  while ((n = std::fread(buf.data(), 1, buf.size(), p)) > 0) r.output.append(buf.data(), n);
  const int status = ::pclose(p);
  r.rc = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

// Runs `spacequant <args>` (args are passed to the shell as written).
inline RunResult run_cli(const std::string& args) { return run_shell(std::string(SPACEQUANT_CLI_PATH) + " " + args); }

// The message of the sq::Error that f throws; a test failure when it throws none.
inline std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const sq::Error& e) {
    return e.what();
  }
  ADD_FAILURE() << "no sq::Error thrown";
  return "";
}

}  // namespace sq::test
