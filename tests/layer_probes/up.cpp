// Compiled with the include path of the dataflow layer (export/dataflow), this file must
// not compile: the HLS generator is above the layer both generators read.
#include "export/hls/csim.h"

int main() { return 0; }
