// One error style for the whole project: an exception that says what was wrong,
// where (file, key, layer, node) and what is allowed. The CLI prints what() and
// exits non-zero; tests assert on the message.
#pragma once

#include <sstream>
#include <stdexcept>
#include <string>

namespace sq {

class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& what) : std::runtime_error(what) {}
};

}  // namespace sq

// SQ_CHECK(cond, "stream" << "able" << message): throws sq::Error when cond is false.
#define SQ_CHECK(cond, msg)                 \
  do {                                      \
    if (!(cond)) {                          \
      std::ostringstream sq_check_os_;      \
      sq_check_os_ << msg;                  \
      throw ::sq::Error(sq_check_os_.str()); \
    }                                       \
  } while (0)

#define SQ_FAIL(msg) SQ_CHECK(false, msg)
