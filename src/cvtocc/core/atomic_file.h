// Writing outputs without ever leaving a half-written file: everything is written to a temporary file in
// the destination's folder and renamed over the destination only when the writer succeeded.
#pragma once

#include <filesystem>
#include <functional>
#include <string_view>

namespace cvtocc {

/// Calls write(tmp) with a fresh temporary path next to `path`, then renames tmp to `path` (atomic on POSIX
/// within one file system). If write throws, or leaves no file at tmp, the temporary file is removed, the
/// destination is left as it was, and the exception propagates. Creates the parent folder if needed.
void write_atomically(const std::filesystem::path& path,
                      const std::function<void(const std::filesystem::path& tmp)>& write);

/// write_atomically for a string (a report, a config, a manifest).
void write_text_atomically(const std::filesystem::path& path, std::string_view text);

/// Reads a whole file; throws an input Error naming the path if it cannot be read.
std::string read_text_file(const std::filesystem::path& path);

}  // namespace cvtocc
