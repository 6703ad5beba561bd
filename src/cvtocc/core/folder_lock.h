// One writer per output folder. A command that writes a folder (train's work folder, eval/infer --out, synth
// --out, a grid's run folders) holds a FolderLock on it while it runs: the file `.<name>.cvtocc-lock` beside the
// folder (beside, not inside, so that replacing the folder wholesale keeps it), locked with flock(2) and naming
// its holder (host, pid, command, start time). A second writer is refused in one line naming the holder; the
// kernel releases the lock of a process that dies, so a lock left by a killed writer is taken over, with a
// warning naming the dead holder.
#pragma once

#include <filesystem>
#include <string>

namespace cvtocc {

/// This machine's host name ("unknown-host" if it has none).
std::string host_name();

class FolderLock {
 public:
  /// Takes the lock of `folder` (which need not exist; its parent is created) for `command` ("train"). Throws an
  /// input Error naming the folder and the holder if another process holds it.
  FolderLock(const std::filesystem::path& folder, const std::string& command);
  ~FolderLock();
  FolderLock(const FolderLock&) = delete;
  FolderLock& operator=(const FolderLock&) = delete;

  /// The lock file.
  const std::filesystem::path& path() const { return path_; }
  /// False where no lock could be had (a parent folder not writable, a file system without flock): the command
  /// went on unlocked, with a warning.
  bool locked() const { return locked_; }
  /// The lock file of `folder` (its absolute, normalised path decides).
  static std::filesystem::path lock_path(const std::filesystem::path& folder);

 private:
  std::filesystem::path path_;
  int fd_ = -1;
  bool locked_ = false;
  bool writable_ = true;  ///< false: another user's lock file, held through a read-only descriptor
};

}  // namespace cvtocc
