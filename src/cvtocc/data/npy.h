// NumPy .npy arrays and .npz archives as LibTorch tensors.
//
// Supported dtypes: bool (|b1), uint8 (|u1), int32 (<i4), int64 (<i8), float32 (<f4), float64 (<f8), either
// byte order on reading, C or Fortran order (Fortran arrays are returned as contiguous C-order tensors with
// the same shape). Writing produces little-endian C-order arrays, format version 1.0 (2.0 for headers over
// 64 KiB), and .npz archives that numpy.load reads. A damaged or mismatched file is an input Error naming
// the file and the member.
#pragma once

#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include <torch/types.h>

#include "cvtocc/data/zip_archive.h"

namespace cvtocc {

/// Parses .npy bytes; `what` names the source in errors ("labels.npz: member semantics").
torch::Tensor parse_npy(const std::string& bytes, const std::string& what);
/// The .npy bytes of a CPU tensor of a supported dtype (any strides).
std::string serialize_npy(const torch::Tensor& tensor);

torch::Tensor load_npy(const std::filesystem::path& path);
/// Written atomically.
void save_npy(const std::filesystem::path& path, const torch::Tensor& tensor);

class NpzReader {
 public:
  static NpzReader open(const std::filesystem::path& path);
  static NpzReader from_bytes(std::string bytes, std::string name);

  /// Array names (member names without ".npy"), in archive order.
  std::vector<std::string> keys() const;
  bool contains(const std::string& key) const;
  /// The array `key`; an input Error names the file if it is missing or damaged.
  torch::Tensor get(const std::string& key) const;
  /// get(), then checks the shape (an empty `shape` accepts any) and that the dtype is one of `dtypes`
  /// (empty: any).
  torch::Tensor get(const std::string& key, const std::vector<int64_t>& shape,
                    const std::vector<torch::ScalarType>& dtypes) const;
  const std::string& name() const { return zip_.name(); }

 private:
  explicit NpzReader(ZipReader zip) : zip_(std::move(zip)) {}
  ZipReader zip_;
};

using NamedTensors = std::vector<std::pair<std::string, torch::Tensor>>;

/// Writes an .npz (deflated like np.savez_compressed, or stored like np.savez) atomically.
void save_npz(const std::filesystem::path& path, const NamedTensors& arrays, bool compress = true);
/// The bytes save_npz would write.
std::string serialize_npz(const NamedTensors& arrays, bool compress = true);

/// "(200, 200, 16)".
std::string shape_string(at::IntArrayRef shape);

}  // namespace cvtocc
