#include "helpers.h"

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <sstream>

namespace fs = std::filesystem;

namespace sq::test {

namespace {

int shell(const std::string& cmd, std::string* output) {
  RunResult r = run_shell(cmd);
  if (output) *output += r.output;
  return r.rc;
}

}  // namespace

std::string temp_dir(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() /
                       ("sq_models_" + std::to_string(::getpid())) / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir.string();
}

// Made once and kept next to the test binary, keyed by the script's content, so that
// ctest's one-process-per-test runs (and parallel ones) share it.
const std::string& torch_reference_dir() {
  static const std::string dir = [] {
    const std::string py = SPACEQUANT_PYTHON;
    const std::string script = std::string(SPACEQUANT_SOURCE_DIR) + "/tests/models/torch_reference.py";
    std::string text;
    {
      std::ifstream in(script, std::ios::binary);
      text.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
    }
    if (text.empty()) {
      ADD_FAILURE() << "cannot read " << script;
      return std::string();
    }
    if (shell(py + " -c 'import torch, torchvision'", nullptr) != 0) return std::string();

    std::ostringstream key;
    key << std::hex << std::hash<std::string>{}(py + text);
    const fs::path out = fs::read_symlink("/proc/self/exe").parent_path() / ("torch_reference_" + key.str());
    if (fs::exists(out / "done")) return out.string();

    const fs::path tmp = out.string() + ".tmp." + std::to_string(::getpid());
    fs::remove_all(tmp);
    std::string log;
    const int rc = shell(py + " " + script + " " + tmp.string(), &log);
    // torch is importable, so a failing script is a test failure, not a skip.
    if (rc != 0 || !fs::exists(tmp / "done")) {
      ADD_FAILURE() << "torch_reference.py failed (rc " << rc << "):\n" << log;
      fs::remove_all(tmp);
      return std::string();
    }
    std::error_code ec;
    fs::rename(tmp, out, ec);  // fails when a parallel run finished first: use its copy
    if (ec) fs::remove_all(tmp);
    if (!fs::exists(out / "done")) {
      ADD_FAILURE() << "cannot move " << tmp << " to " << out << ": " << ec.message();
      return std::string();
    }
    return out.string();
  }();
  return dir;
}


}  // namespace sq::test

namespace {

// Removes this process's temporary folders after the last test.
class TempCleanup : public ::testing::Environment {
 public:
  void TearDown() override {
    std::error_code ec;
    fs::remove_all(fs::temp_directory_path() / ("sq_models_" + std::to_string(::getpid())), ec);
  }
};
[[maybe_unused]] ::testing::Environment* const kCleanup =
    ::testing::AddGlobalTestEnvironment(new TempCleanup);

}  // namespace
