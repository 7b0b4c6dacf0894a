#include "commands.h"
#include "util/error.h"

namespace sq::cli {

int info(int argc, char** argv) { SQ_FAIL("'info' is not implemented yet"); }

}  // namespace sq::cli
