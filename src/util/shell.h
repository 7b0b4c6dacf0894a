// Running the outside tools the FPGA backends drive (cmake, Verilator, Yosys): quoting,
// a logged command that must succeed, and whether a tool is installed.
#pragma once

#include <string>

namespace sq {

// `s` as one POSIX shell word.
std::string shell_quote(const std::string& s);

// Runs `command` with its output appended to `log`; a non-zero exit is an error naming
// `what` and the log.
void run_logged(const std::string& command, const std::string& log, const std::string& what);

// Whether `program` is found on PATH.
bool program_on_path(const std::string& program);

}  // namespace sq
