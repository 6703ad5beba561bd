// Writing outputs without ever leaving a half-written file: everything is written to a temporary file in
// the destination's folder and renamed over the destination only when the writer succeeded.
#pragma once

#include <filesystem>
#include <functional>
#include <string>
#include <string_view>

namespace cvtocc {

/// Calls write(tmp) with a fresh temporary path next to `path`, then renames tmp to `path` (atomic on POSIX
/// within one file system). If write throws, or leaves no file at tmp, the temporary file is removed, the
/// destination is left as it was, and the exception propagates. Creates the parent folder if needed.
void write_atomically(const std::filesystem::path& path,
                      const std::function<void(const std::filesystem::path& tmp)>& write);

/// This process's name in its temporaries: `<pid>@<host>` (the host's dots as '_'), so that writers on several
/// machines sharing a folder tell their temporaries apart.
std::string writer_tag();

/// Removes what killed writers left in `dir`: the entries named `prefix` + a process id (+ `@host`) (+ anything
/// after a '.') whose process ran on this machine and no longer runs. Temporaries of live processes, this one
/// included, and of other hosts (whose processes cannot be seen from here) are kept; a name without a host is
/// taken to be this machine's. write_atomically calls it for its destination's temporaries, so a checkpoint write cut short by a kill
/// is cleaned up by the next write of the same file.
void remove_stale_temporaries(const std::filesystem::path& dir, const std::string& prefix);

/// A folder of outputs written file by file and published only when all of it is written: the files go to a
/// hidden folder inside it, `final/.cvtocc-partial-<pid>` (path()), and commit() moves them into `final` (files
/// already there under other names are kept, same names are replaced; commit(true) first removes everything
/// else `final` holds, so it ends up holding exactly the staged files). Without commit() (an exception) the
/// destructor removes the partial folder and `final` holds what it held before (it is created if it did not
/// exist); a killed process's partial folder is removed by the next StagedFolder of the same destination.
class StagedFolder {
 public:
  explicit StagedFolder(std::filesystem::path final);
  ~StagedFolder();
  StagedFolder(const StagedFolder&) = delete;
  StagedFolder& operator=(const StagedFolder&) = delete;
  /// Where to write the files.
  const std::filesystem::path& path() const { return staging_; }
  /// Moves the staged files into place; `replace_existing` removes the rest of `final` first.
  void commit(bool replace_existing = false);

 private:
  std::filesystem::path final_, staging_;
  bool committed_ = false;
};

/// write_atomically for a string (a report, a config, a manifest).
void write_text_atomically(const std::filesystem::path& path, std::string_view text);

/// Reads a whole file; throws an input Error naming the path if it cannot be read.
std::string read_text_file(const std::filesystem::path& path);

}  // namespace cvtocc
