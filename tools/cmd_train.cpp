#include "commands.h"
#include "util/error.h"

namespace sq::cli {

int train(int argc, char** argv) { SQ_FAIL("'train' is not implemented yet"); }

}  // namespace sq::cli
