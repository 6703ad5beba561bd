// A minimal ZIP container for .npz files: reads archives with stored (0) or deflated (8) members, including
// the zip64 records that numpy writes (np.savez forces zip64 local headers), and writes deflated or stored
// archives. Every offset and size is bounds-checked; a damaged archive is an input Error naming the file
// (and the member), never a crash.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace cvtocc {

class ZipReader {
 public:
  /// Reads the whole file and its central directory.
  static ZipReader open(const std::filesystem::path& path);
  /// Parses an archive held in memory; `name` is used in errors.
  static ZipReader from_bytes(std::string bytes, std::string name);

  std::vector<std::string> member_names() const;
  bool contains(const std::string& member) const;
  /// The uncompressed bytes of a member (CRC-32 checked).
  std::string read(const std::string& member) const;
  const std::string& name() const { return name_; }

 private:
  struct Entry {
    std::string name;
    uint16_t method = 0;
    uint32_t crc = 0;
    uint64_t compressed_size = 0;
    uint64_t uncompressed_size = 0;
    uint64_t local_header_offset = 0;
  };
  const Entry& entry(const std::string& member) const;
  std::string name_;
  std::string bytes_;
  std::vector<Entry> entries_;
};

struct ZipMember {
  std::string name;
  std::string data;
};

/// The bytes of a ZIP archive holding `members`, deflated (level 6) or stored.
std::string make_zip(const std::vector<ZipMember>& members, bool compress);

}  // namespace cvtocc
