#include "commands.h"
#include "util/error.h"

namespace sq::cli {

int import_weights(int argc, char** argv) { SQ_FAIL("'import' is not implemented yet"); }

}  // namespace sq::cli
