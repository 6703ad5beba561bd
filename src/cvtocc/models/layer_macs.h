// The named layer ranges of a network's forward pass: each is the op profiler's scope around that layer
// (RECORD_USER_SCOPE, free when no profiler runs) and its multiply-accumulates at a given input size, so that a
// profile gives each layer's arithmetic rate. The modules that open a scope name it through the same function
// that names its count, so the two cannot drift apart.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace cvtocc {

struct LayerMacs {
  std::string scope;  ///< the profiler's range name, "layer img_backbone.layer3"
  int64_t macs = 0;   ///< at the input size asked for (all cameras)
};

/// In the order of the forward pass.
using LayerMacsList = std::vector<LayerMacs>;

/// "layer " + name: the prefix that marks a layer range among the profiler's ops.
inline std::string layer_scope(const std::string& name) { return "layer " + name; }

}  // namespace cvtocc
