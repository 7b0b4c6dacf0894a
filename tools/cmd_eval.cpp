#include "commands.h"
#include "util/error.h"

namespace sq::cli {

int eval(int argc, char** argv) { SQ_FAIL("'eval' is not implemented yet"); }

}  // namespace sq::cli
