#include "commands.h"
#include "util/error.h"

namespace sq::cli {

int score(int argc, char** argv) { SQ_FAIL("'score' is not implemented yet"); }

}  // namespace sq::cli
