// Compiled with the include path of the dataflow layer, this file must compile: the
// graph's data types and util/ are below it.
#include "export/ir/datatype.h"
#include "util/strings.h"

int main() { return 0; }
