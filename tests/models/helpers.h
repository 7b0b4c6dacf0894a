// Shared by tests/models: PyTorch reference data (made once per test run by
// torch_reference.py) and running the CLI.
#pragma once

#include <string>

#include "support/test_support.h"  // run_cli, run_shell, error_of

namespace sq::test {

// The folder torch_reference.py wrote, or "" when Python with torchvision is not
// available (tests then GTEST_SKIP). Runs the script once per script version; the
// result is cached next to the test binary.
const std::string& torch_reference_dir();

// A fresh, empty folder for one test.
std::string temp_dir(const std::string& name);


}  // namespace sq::test

#define SQ_REQUIRE_TORCH_REFERENCE()                                                  \
  do {                                                                                \
    if (::sq::test::torch_reference_dir().empty())                                    \
      GTEST_SKIP() << "python3 with torch + torchvision is not available";            \
  } while (0)
