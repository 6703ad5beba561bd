#include "cvtocc/infer/prediction_files.h"

#include <cstdio>

#include "cvtocc/core/error.h"
#include "cvtocc/data/npy.h"

namespace cvtocc {

std::filesystem::path prediction_path(const std::filesystem::path& pred_dir, const std::string& scene,
                                      int64_t frame_index) {
  char name[32];
  std::snprintf(name, sizeof(name), "%03lld.npz", static_cast<long long>(frame_index));
  return pred_dir / scene / name;
}

void write_prediction(const std::filesystem::path& path, const torch::Tensor& semantics) {
  CVTOCC_INTERNAL_CHECK(semantics.dim() == 3 && semantics.scalar_type() == torch::kUInt8,
                        "write_prediction: expected uint8 [X, Y, Z]");
  save_npz(path, {{"semantics", semantics.contiguous()}});
}

namespace {

torch::Tensor checked_prediction(const NpzReader& npz, const std::array<int64_t, 3>& dims, int64_t num_classes) {
  if (!npz.contains("semantics")) throw input_error(npz.name(), ": no 'semantics' array in the prediction file");
  const auto t = npz.get("semantics", {dims[0], dims[1], dims[2]},
                         {torch::kUInt8, torch::kInt8, torch::kInt16, torch::kInt32, torch::kInt64});
  const auto as_long = t.to(torch::kLong);
  const int64_t lo = as_long.min().item<int64_t>(), hi = as_long.max().item<int64_t>();
  if (lo < 0 || hi >= num_classes) {
    throw input_error(npz.name(), ": prediction labels span ", lo, "..", hi, ", outside 0..", num_classes - 1);
  }
  return as_long.to(torch::kUInt8);
}

}  // namespace

torch::Tensor read_prediction(const std::filesystem::path& path, const std::array<int64_t, 3>& dims,
                              int64_t num_classes) {
  if (!std::filesystem::exists(path)) throw input_error(path.string(), ": missing prediction file");
  return checked_prediction(NpzReader::open(path), dims, num_classes);
}

torch::Tensor parse_prediction(std::string bytes, const std::string& what, const std::array<int64_t, 3>& dims,
                               int64_t num_classes) {
  return checked_prediction(NpzReader::from_bytes(std::move(bytes), what), dims, num_classes);
}

}  // namespace cvtocc
