#include "cvtocc/core/atomic_file.h"

#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <sstream>
#include <vector>

#include "cvtocc/core/error.h"

namespace cvtocc {
namespace fs = std::filesystem;

namespace {
std::string host_token() {
  char buf[256] = {0};
  std::string h = ::gethostname(buf, sizeof(buf) - 1) == 0 && buf[0] ? buf : "unknown-host";
  for (char& c : h) {
    if (c == '.' || c == '/' || c == '@') c = '_';
  }
  return h;
}
}  // namespace

std::string writer_tag() { return std::to_string(::getpid()) + "@" + host_token(); }

void remove_stale_temporaries(const fs::path& dir, const std::string& prefix) {
  const std::string this_host = host_token();
  std::error_code ec;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    const std::string name = it->path().filename().string();
    if (name.size() <= prefix.size() || name.compare(0, prefix.size(), prefix) != 0) continue;
    std::size_t i = prefix.size();
    long long pid = 0;
    while (i < name.size() && name[i] >= '0' && name[i] <= '9' && pid < (1LL << 40)) pid = pid * 10 + (name[i++] - '0');
    if (i == prefix.size() || pid <= 0 || pid >= (1LL << 31)) continue;
    if (i < name.size() && name[i] == '@') {  // the writer's host: only this machine's processes can be checked
      const std::size_t end = name.find('.', i + 1);
      if (name.substr(i + 1, end == std::string::npos ? std::string::npos : end - i - 1) != this_host) continue;
      i = end == std::string::npos ? name.size() : end;
    }
    if (i < name.size() && name[i] != '.') continue;
    const bool alive = ::kill(static_cast<pid_t>(pid), 0) == 0 || errno == EPERM;
    if (alive) continue;
    std::error_code ignored;
    fs::remove_all(it->path(), ignored);
  }
}

namespace {
// The folder that holds `path` (created if needed) after the temporaries of killed writers named
// `.<filename><kind><pid>...` are removed from it.
fs::path prepared_parent(const fs::path& path, const std::string& kind) {
  const fs::path parent = path.has_parent_path() ? path.parent_path() : fs::path(".");
  std::error_code ec;
  fs::create_directories(parent, ec);
  if (ec) throw input_error(parent.string(), ": cannot create folder: ", ec.message());
  remove_stale_temporaries(parent, "." + path.filename().string() + kind);
  return parent;
}
}  // namespace

void write_atomically(const fs::path& path, const std::function<void(const fs::path& tmp)>& write) {
  static std::atomic<unsigned> counter{0};
  const std::string tmp_prefix = "." + path.filename().string() + ".tmp.";
  const fs::path parent = prepared_parent(path, ".tmp.");
  std::error_code ec;
  const fs::path tmp = parent / (tmp_prefix + writer_tag() + "." + std::to_string(counter++));
  try {
    write(tmp);
  } catch (...) {
    fs::remove(tmp, ec);
    throw;
  }
  if (!fs::exists(tmp)) throw internal_error(path.string(), ": the writer produced no file");
  fs::rename(tmp, path, ec);
  if (ec) {
    std::error_code ignored;
    fs::remove(tmp, ignored);
    throw input_error(path.string(), ": cannot write: ", ec.message());
  }
}

namespace {
constexpr const char* kPartialPrefix = ".cvtocc-partial-";
}  // namespace

StagedFolder::StagedFolder(fs::path final) : final_(std::move(final)) {
  // Staged inside the destination: the same file system (commit only renames) and no need to write its parent.
  std::error_code ec;
  fs::create_directories(final_, ec);
  if (ec) throw input_error(final_.string(), ": cannot create folder: ", ec.message());
  remove_stale_temporaries(final_, kPartialPrefix);
  staging_ = final_ / (kPartialPrefix + writer_tag());
  fs::remove_all(staging_, ec);
  fs::create_directories(staging_, ec);
  if (ec) throw input_error(staging_.string(), ": cannot create folder: ", ec.message());
}

StagedFolder::~StagedFolder() {
  if (committed_) return;
  std::error_code ignored;
  fs::remove_all(staging_, ignored);
}

namespace {
// Moves every file under `from` to the same relative place under `to`, creating folders. Each folder is listed
// before anything is renamed out of it (renaming while iterating is unspecified).
void move_tree(const fs::path& from, const fs::path& to) {
  fs::create_directories(to);
  const std::vector<fs::directory_entry> entries{fs::directory_iterator(from), fs::directory_iterator()};
  for (const auto& e : entries) {
    const fs::path dest = to / e.path().filename();
    if (e.is_directory() && !e.is_symlink()) {
      move_tree(e.path(), dest);
    } else {
      fs::rename(e.path(), dest);
    }
  }
}
}  // namespace

void StagedFolder::commit(bool replace_existing) {
  CVTOCC_INTERNAL_CHECK(!committed_, "StagedFolder::commit called twice");
  try {
    if (replace_existing) {
      for (const auto& e : std::vector<fs::directory_entry>{fs::directory_iterator(final_), fs::directory_iterator()}) {
        if (e.path() != staging_) fs::remove_all(e.path());
      }
    }
    move_tree(staging_, final_);
    for (const auto& e : fs::recursive_directory_iterator(staging_)) {
      if (!e.is_directory()) {
        throw input_error(final_.string(), ": could not move ", e.path().string(), " into place");
      }
    }
  } catch (const fs::filesystem_error& e) {
    throw input_error(final_.string(), ": cannot move the finished outputs into place: ", e.code().message());
  }
  committed_ = true;
  std::error_code ignored;
  fs::remove_all(staging_, ignored);
}

void write_text_atomically(const fs::path& path, std::string_view text) {
  write_atomically(path, [&](const fs::path& tmp) {
    std::ofstream out(tmp, std::ios::binary);
    if (!out) throw input_error(path.string(), ": cannot open for writing: ", std::strerror(errno));
    out.write(text.data(), static_cast<std::streamsize>(text.size()));
    out.flush();
    if (!out) throw input_error(path.string(), ": write failed: ", std::strerror(errno));
  });
}

std::string read_text_file(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw input_error(path.string(), ": cannot open: ", std::strerror(errno));
  std::ostringstream buf;
  buf << in.rdbuf();
  if (in.bad()) throw input_error(path.string(), ": read failed");
  return buf.str();
}

}  // namespace cvtocc
