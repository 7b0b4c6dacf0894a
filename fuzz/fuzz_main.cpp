// One libFuzzer target per parser: built once per line of targets.txt with
// SQ_FUZZ_TARGET set to it (fuzz/CMakeLists.txt).
#include <cstdlib>

#include "parsers.h"

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  const char* seed = std::getenv("SQ_FUZZ_WRITE_SEED");
  sq::fuzz::init_target(SQ_FUZZ_TARGET, seed ? seed : "");
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  sq::fuzz::parse_input(SQ_FUZZ_TARGET, data, size);
  return 0;
}
