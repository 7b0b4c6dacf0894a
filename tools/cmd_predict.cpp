#include "commands.h"
#include "util/error.h"

namespace sq::cli {

int predict(int argc, char** argv) { SQ_FAIL("'predict' is not implemented yet"); }

}  // namespace sq::cli
