// Prediction files (the brief's interface): PRED_DIR/<scene>/<frame index, 3 digits>.npz holding `semantics`,
// uint8 [X, Y, Z] in the training label space (Waymo 0..15, free = 15; nuScenes 0..17, free = 17). Any method's
// predictions in this layout can be scored by `cvtocc eval --pred-dir`.
#pragma once

#include <array>
#include <filesystem>
#include <string>

#include <torch/types.h>

namespace cvtocc {

std::filesystem::path prediction_path(const std::filesystem::path& pred_dir, const std::string& scene,
                                      int64_t frame_index);
/// Writes atomically; semantics uint8 [X, Y, Z].
void write_prediction(const std::filesystem::path& path, const torch::Tensor& semantics);
/// Reads and checks one prediction file: the key, uint8 (or another integer type with values in range), the
/// shape `dims` and values < num_classes. Any deviation is an input Error naming the file.
torch::Tensor read_prediction(const std::filesystem::path& path, const std::array<int64_t, 3>& dims,
                              int64_t num_classes);
/// The same checks on a prediction file's bytes; `what` names it in errors.
torch::Tensor parse_prediction(std::string bytes, const std::string& what, const std::array<int64_t, 3>& dims,
                               int64_t num_classes);

}  // namespace cvtocc
