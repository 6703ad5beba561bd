// The class-prior baseline of the demo: for every height level, the most frequent class among the valid voxels
// of a split's labels (free included); it predicts that class for the whole level of every frame. It knows
// nothing of images, so any model worth its training must beat it.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "cvtocc/data/manifest.h"
#include "cvtocc/data/occ_labels.h"

namespace cvtocc {

/// One class per height level (size Z), fitted on `split`.
std::vector<int64_t> fit_class_prior(const Manifest& manifest, const std::string& split, const MaskPolicy& masks);

/// Writes the prior's prediction file for every frame of `split` under pred_dir; returns the frame count.
int64_t write_class_prior_predictions(const Manifest& manifest, const std::string& split,
                                      const std::vector<int64_t>& prior, const std::filesystem::path& pred_dir);

}  // namespace cvtocc
