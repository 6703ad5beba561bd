// What autocast (core/precision.h) does here and now, for code that prepares its operands itself: a copy that
// both lays out and casts an input makes one pass over memory instead of two.
#pragma once

#include <optional>

#include <torch/types.h>

namespace cvtocc {

/// The type autocast gives matrix products and convolutions of `device` at this point: its dtype while an
/// AutocastScope is on and no Float32Island excludes it, else none.
std::optional<c10::ScalarType> active_autocast_type(const torch::Device& device);

}  // namespace cvtocc
