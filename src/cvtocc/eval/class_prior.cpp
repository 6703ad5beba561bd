#include "cvtocc/eval/class_prior.h"

#include <torch/torch.h>

#include "cvtocc/core/atomic_file.h"
#include "cvtocc/core/error.h"
#include "cvtocc/geometry/voxel_grid.h"
#include "cvtocc/infer/prediction_files.h"

namespace cvtocc {

std::vector<int64_t> fit_class_prior(const Manifest& manifest, const std::string& split, const MaskPolicy& masks) {
  const VoxelGrid grid(manifest.grid);
  const int64_t C = static_cast<int64_t>(manifest.classes.size()), Z = grid.size_z();
  auto counts = torch::zeros({Z, C}, torch::kInt64);
  int64_t frames = 0;
  for (const Scene* s : manifest.scenes_of(split)) {
    for (const Frame& f : s->frames) {
      if (f.label.empty()) continue;
      const auto l = read_occ_labels(manifest.resolve(f.label), manifest.label_format, grid.dims(), C, masks);
      const auto z = torch::arange(Z, torch::kLong).view({1, 1, Z}).expand_as(l.valid);
      const auto key = (z * C + l.semantics.to(torch::kLong)).masked_select(l.valid);
      counts += torch::bincount(key, {}, Z * C).view({Z, C});
      ++frames;
    }
  }
  if (frames == 0) throw input_error(manifest.root.string(), ": split '", split, "' has no labelled frames to fit the class prior");
  std::vector<int64_t> prior;
  const auto best = counts.argmax(1);
  for (int64_t z = 0; z < Z; ++z) {
    prior.push_back(counts[z].sum().item<int64_t>() == 0 ? manifest.free_label : best[z].item<int64_t>());
  }
  return prior;
}

int64_t write_class_prior_predictions(const Manifest& manifest, const std::string& split,
                                      const std::vector<int64_t>& prior, const std::filesystem::path& pred_dir) {
  const VoxelGrid grid(manifest.grid);
  CVTOCC_CHECK(static_cast<int64_t>(prior.size()) == grid.size_z(), "class prior: expected ", grid.size_z(),
               " levels, got ", prior.size());
  const auto levels = torch::tensor(prior, torch::kLong).to(torch::kUInt8);
  const auto volume = levels.view({1, 1, -1}).expand({grid.size_x(), grid.size_y(), grid.size_z()}).contiguous();
  StagedFolder staged(pred_dir);  // all or nothing
  int64_t n = 0;
  for (const Scene* s : manifest.scenes_of(split)) {
    for (const Frame& f : s->frames) {
      write_prediction(prediction_path(staged.path(), s->name, f.index), volume);
      ++n;
    }
  }
  staged.commit();
  return n;
}

}  // namespace cvtocc
