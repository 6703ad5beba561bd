// The zip container and every .npy member of an .npz (data/zip_archive, data/npy).
#include "cvtocc/data/npy.h"
#include "fuzz_target.h"

void cvtocc::fuzz::read_input(const std::string& bytes) {
  const auto npz = NpzReader::from_bytes(bytes, "fuzz.npz");
  for (const auto& key : npz.keys()) npz.get(key);
}
