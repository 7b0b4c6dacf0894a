#include "commands.h"
#include "util/error.h"

namespace sq::cli {

int synth(int argc, char** argv) { SQ_FAIL("'synth' is not implemented yet"); }

}  // namespace sq::cli
