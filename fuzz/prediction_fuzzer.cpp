// Prediction files as `cvtocc eval --pred-dir` reads them (infer/prediction_files), on the tiny grid
// (50 x 50 x 8, 16 classes).
#include "cvtocc/infer/prediction_files.h"
#include "fuzz_target.h"

void cvtocc::fuzz::read_input(const std::string& bytes) { parse_prediction(bytes, "fuzz/000.npz", {50, 50, 8}, 16); }
