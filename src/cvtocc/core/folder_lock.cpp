#include "cvtocc/core/folder_lock.h"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <ctime>

#include <spdlog/spdlog.h>

#include "cvtocc/core/error.h"

namespace cvtocc {

namespace fs = std::filesystem;

std::string host_name() {
  char buf[256] = {0};
  if (::gethostname(buf, sizeof(buf) - 1) != 0 || buf[0] == '\0') return "unknown-host";
  return buf;
}

namespace {

std::string utc_now_text() {
  const std::time_t t = std::time(nullptr);
  std::tm tm{};
  ::gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof(buf), "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

std::string read_fd(int fd) {
  std::string out;
  char buf[512];
  if (::lseek(fd, 0, SEEK_SET) < 0) return out;
  for (ssize_t n; (n = ::read(fd, buf, sizeof buf)) != 0;) {
    if (n < 0) {
      if (errno == EINTR) continue;
      break;
    }
    out.append(buf, static_cast<size_t>(n));
  }
  while (!out.empty() && (out.back() == '\n' || out.back() == '\r')) out.pop_back();
  return out;
}

}  // namespace

fs::path FolderLock::lock_path(const fs::path& folder) {
  fs::path abs = fs::weakly_canonical(fs::absolute(folder)).lexically_normal();
  if (!abs.empty() && abs.filename().empty()) abs = abs.parent_path();  // a trailing separator
  const fs::path parent = abs.parent_path();
  if (parent.empty() || parent == abs) return abs / ".cvtocc-lock";  // the file system's root
  return parent / ("." + abs.filename().string() + ".cvtocc-lock");
}

FolderLock::FolderLock(const fs::path& folder, const std::string& command) : path_(lock_path(folder)) {
  std::error_code ec;
  fs::create_directories(path_.parent_path(), ec);
  if (ec) throw input_error(path_.parent_path().string(), ": cannot create folder (", ec.message(), ")");
  // Where no lock can be had (a parent folder this user may not write, a file system without flock such as Lustre
  // without -o flock), the command goes on unlocked, said once: refusing would stop work that ran before.
  const auto unlocked = [&](const std::string& why) {
    spdlog::warn("{}: not locked against a second writer ({})", folder.string(), why);
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
    locked_ = false;
  };
  for (int attempt = 0;; ++attempt) {
    fd_ = ::open(path_.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0664);
    if (fd_ < 0 && errno == EACCES && fs::exists(path_)) {
      fd_ = ::open(path_.c_str(), O_RDONLY | O_CLOEXEC);  // another user's stale lock: flock works read-only too
      writable_ = false;
    }
    if (fd_ < 0) {
      const int err = errno;
      if (err == EACCES || err == EROFS || err == EPERM) {
        unlocked(std::string("cannot create ") + path_.string() + ": " + std::strerror(err));
        return;
      }
      throw input_error(folder.string(), ": cannot create the lock file ", path_.string(), " (", std::strerror(err),
                        ")");
    }
    int rc;
    while ((rc = ::flock(fd_, LOCK_EX | LOCK_NB)) != 0 && errno == EINTR) {
    }
    if (rc != 0) {
      const int err = errno;
      if (err == ENOSYS || err == EOPNOTSUPP || err == ENOLCK || err == EINVAL) {
        unlocked(std::string("the file system of ") + path_.parent_path().string() + " has no flock: " +
                 std::strerror(err));
        return;
      }
      const std::string holder = read_fd(fd_);
      ::close(fd_);
      fd_ = -1;
      if (err == EWOULDBLOCK) {
        throw input_error(folder.string(), ": another process is writing this folder (",
                          holder.empty() ? std::string("its lock ") + path_.string() : holder,
                          "); wait for it to finish or stop it");
      }
      throw input_error(path_.string(), ": cannot lock ", folder.string(), " (", std::strerror(err), ")");
    }
    // The file may have been unlinked by its last holder between our open and our flock: then we hold a lock
    // nobody else can see. Only a lock on the file that the path names counts.
    struct stat mine {}, named {};
    if (::fstat(fd_, &mine) == 0 && ::stat(path_.c_str(), &named) == 0 && mine.st_ino == named.st_ino &&
        mine.st_dev == named.st_dev) {
      break;
    }
    ::close(fd_);
    fd_ = -1;
    writable_ = true;
    if (attempt > 100) throw input_error(path_.string(), ": cannot lock ", folder.string(), " (it keeps changing)");
  }
  locked_ = true;
  const std::string previous = read_fd(fd_);
  if (!previous.empty()) {
    spdlog::warn("{}: taking over the lock of a writer that no longer runs ({})", folder.string(), previous);
  }
  if (!writable_) return;  // another user's file: held, but it keeps naming its last writer
  const std::string me = "host " + host_name() + ", pid " + std::to_string(::getpid()) + ", " + command +
                         ", since " + utc_now_text();
  if (::ftruncate(fd_, 0) != 0 || ::lseek(fd_, 0, SEEK_SET) < 0 ||
      ::write(fd_, (me + "\n").data(), me.size() + 1) != static_cast<ssize_t>(me.size() + 1)) {
    const int err = errno;
    ::close(fd_);
    fd_ = -1;
    throw input_error(path_.string(), ": cannot write the lock of ", folder.string(), " (", std::strerror(err), ")");
  }
}

FolderLock::~FolderLock() {
  if (fd_ < 0) return;
  // Emptied before unlocking: a file left behind (an unlink that races a new holder's open) names nobody.
  std::error_code ec;
  if (writable_) {
    (void)!::ftruncate(fd_, 0);
    fs::remove(path_, ec);
  }
  ::flock(fd_, LOCK_UN);
  ::close(fd_);
}

}  // namespace cvtocc
