// C simulation's clock: every unit counts the iterations of its pipelined loop (one
// per clock at II=1) for each frame it processes. Synthesis compiles it away.
#pragma once

#include <cstdint>
#include <map>
#include <string>

namespace sqhls {

#ifndef __SYNTHESIS__
// unit name -> cycles of the frames simulated so far
inline std::map<std::string, uint64_t>& cycle_log() {
  static std::map<std::string, uint64_t> log;
  return log;
}
inline void record_cycles(const char* unit, uint64_t cycles) { cycle_log()[unit] += cycles; }
#else
inline void record_cycles(const char*, uint64_t) {}
#endif

}  // namespace sqhls
