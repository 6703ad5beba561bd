// One .npy array (data/npy).
#include "cvtocc/data/npy.h"
#include "fuzz_target.h"

void cvtocc::fuzz::read_input(const std::string& bytes) { parse_npy(bytes, "fuzz.npy"); }
