// The safetensors format (weights, parity-harness inputs and outputs): an 8-byte little-endian header length,
// a JSON header {name: {dtype, shape, data_offsets}, "__metadata__": {...}}, then the raw little-endian data.
#pragma once

#include <filesystem>
#include <map>
#include <string>

#include <torch/types.h>

#include "cvtocc/data/npy.h"

namespace cvtocc {

struct SafetensorsFile {
  NamedTensors tensors;                          ///< in file order (sorted by data offset)
  std::map<std::string, std::string> metadata;  ///< the optional "__metadata__" strings
};

/// Parses safetensors bytes; `what` names the source in errors.
SafetensorsFile parse_safetensors(const std::string& bytes, const std::string& what);
SafetensorsFile load_safetensors(const std::filesystem::path& path);
/// The "__metadata__" strings of a safetensors file, reading its header only (not the tensors' data). Throws an
/// input Error naming the file if it is missing or its header is not a safetensors header.
std::map<std::string, std::string> load_safetensors_metadata(const std::filesystem::path& path);

/// The model tensors of a cvtocc checkpoint or of a plain weights file: every tensor whose name has no '/'
/// (a checkpoint's optimizer and RNG state live under "optim/..." and "rng/..."). Throws an input Error naming
/// the file if it is missing, unreadable or holds no model tensor.
NamedTensors load_model_weights(const std::filesystem::path& path);

/// Supported dtypes: F64, F32, F16, BF16, I64, I32, I16, I8, U8, BOOL. Tensors are stored in the given order.
std::string serialize_safetensors(const NamedTensors& tensors, const std::map<std::string, std::string>& metadata = {});
/// Written atomically.
void save_safetensors(const std::filesystem::path& path, const NamedTensors& tensors,
                      const std::map<std::string, std::string>& metadata = {});

}  // namespace cvtocc
