#include "util/shell.h"

#include <cstdlib>

#include "util/error.h"

namespace sq {

std::string shell_quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

void run_logged(const std::string& command, const std::string& log, const std::string& what) {
  const int rc = std::system((command + " >> " + shell_quote(log) + " 2>&1").c_str());
  SQ_CHECK(rc == 0, what << " failed (exit status " << rc << "); see " << log);
}

bool program_on_path(const std::string& program) {
  return std::system(("command -v " + shell_quote(program) + " > /dev/null 2>&1").c_str()) == 0;
}

}  // namespace sq
