// An in-memory FileOps for tests and the restore fuzz target: files and directories live in
// maps, so a state directory can be built from bytes, damaged, removed or filled up without
// disk I/O. Not for production (it allocates on every call).
#pragma once

#include <fcntl.h>

#include <algorithm>
#include <cerrno>
#include <cstdint>
#include <cstring>
#include <iterator>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "io/file_ops.h"

namespace fg::io::testing {

class MemFileOps final : public FileOps {
 public:
  /// Total bytes all files may hold (a full disk: writes beyond fail with ENOSPC).
  std::size_t capacity_bytes = static_cast<std::size_t>(-1);
  /// Every mutation fails with EROFS (a read-only remount).
  bool read_only = false;
  /// A power cut after this many more mutations (open for writing, write, truncate, rename,
  /// unlink, mkdir): from then on read_only. -1: never. The files are then what a restart sees.
  long mutations_until_cut = -1;
  /// Calls of each kind, for assertions.
  long writes = 0, fsyncs = 0, renames = 0;

  MemFileOps() { dirs_[""] = next_ino_++; }

  // --- test helpers -------------------------------------------------------------------------
  void add_dir(const std::string& path) { dirs_[path] = next_ino_++; }
  void put(const std::string& path, std::vector<std::uint8_t> bytes) {
    auto n = std::make_shared<Node>();
    n->data = std::move(bytes);
    n->ino = next_ino_++;
    files_[path] = n;
  }
  bool has(const std::string& path) const { return files_.count(path) != 0; }
  std::vector<std::uint8_t> get(const std::string& path) const {
    const auto it = files_.find(path);
    return it == files_.end() ? std::vector<std::uint8_t>{} : it->second->data;
  }
  /// rm -rf: the directory and every file under it (open descriptors keep their file).
  void remove_all(const std::string& dir) {
    for (auto it = files_.begin(); it != files_.end();) {
      it = it->first.rfind(dir + "/", 0) == 0 ? files_.erase(it) : std::next(it);
    }
    dirs_.erase(dir);
  }
  /// Names of the files directly in `dir`.
  std::vector<std::string> list(const std::string& dir) const {
    std::vector<std::string> out;
    for (const auto& [name, node] : files_) {
      if (parent(name) == dir) out.push_back(name.substr(dir.size() + 1));
    }
    return out;
  }
  std::size_t used_bytes() const {
    std::size_t n = 0;
    for (const auto& [name, node] : files_) n += node->data.size();
    return n;
  }

  // --- FileOps ------------------------------------------------------------------------------
  /// Counts a mutation against mutations_until_cut; true when it is refused.
  bool cut() {
    if (mutations_until_cut == 0) read_only = true;
    if (mutations_until_cut > 0) --mutations_until_cut;
    return read_only;
  }
  int open(const char* path, int flags, unsigned) override {
    const std::string p = path;
    if ((flags & O_DIRECTORY) != 0) return dirs_.count(p) != 0 ? add_fd({}, false, false) : -ENOENT;
    auto it = files_.find(p);
    const bool writing = (flags & O_ACCMODE) != O_RDONLY;
    if (writing && cut()) return -EROFS;
    if (it == files_.end()) {
      if ((flags & O_CREAT) == 0) return dirs_.count(p) != 0 ? -EISDIR : -ENOENT;
      if (dirs_.count(parent(p)) == 0) return -ENOENT;
      put(p, {});
      it = files_.find(p);
    } else if ((flags & O_TRUNC) != 0 && writing) {
      it->second->data.clear();
    }
    return add_fd(it->second, (flags & O_APPEND) != 0, writing);
  }
  std::int64_t read(int fd, void* buf, std::size_t n) override {
    Fd* f = find(fd);
    if (f == nullptr || !f->node) return -EBADF;
    const auto& d = f->node->data;
    if (f->offset >= d.size()) return 0;
    const std::size_t k = std::min(n, d.size() - f->offset);
    std::memcpy(buf, d.data() + f->offset, k);
    f->offset += k;
    return static_cast<std::int64_t>(k);
  }
  std::int64_t write(int fd, const void* buf, std::size_t n) override {
    ++writes;
    Fd* f = find(fd);
    if (f == nullptr || !f->node || !f->writable) return -EBADF;
    if (cut()) return -EROFS;
    auto& d = f->node->data;
    if (f->append) f->offset = d.size();
    const std::size_t grow = f->offset + n > d.size() ? f->offset + n - d.size() : 0;
    const std::size_t used = used_bytes();
    std::size_t k = n;
    if (grow > 0 && used + grow > capacity_bytes) {
      const std::size_t room = capacity_bytes > used ? capacity_bytes - used : 0;
      k = n - grow + room;  // the overwritten part plus what still fits
      if (k == 0) return -ENOSPC;
    }
    if (f->offset + k > d.size()) d.resize(f->offset + k);
    std::memcpy(d.data() + f->offset, buf, k);
    f->offset += k;
    return static_cast<std::int64_t>(k);
  }
  int fsync(int fd) override {
    ++fsyncs;
    return find(fd) != nullptr ? 0 : -EBADF;
  }
  int ftruncate(int fd, std::int64_t length) override {
    Fd* f = find(fd);
    if (f == nullptr || !f->node) return -EBADF;
    if (cut()) return -EROFS;
    f->node->data.resize(static_cast<std::size_t>(length));
    return 0;
  }
  int close(int fd) override { return fds_.erase(fd) != 0 ? 0 : -EBADF; }
  int rename(const char* from, const char* to) override {
    ++renames;
    if (cut()) return -EROFS;
    const auto it = files_.find(from);
    if (it == files_.end()) return -ENOENT;
    if (dirs_.count(parent(to)) == 0) return -ENOENT;
    auto node = it->second;
    files_.erase(it);
    files_[to] = node;
    return 0;
  }
  int unlink(const char* path) override {
    if (cut()) return -EROFS;
    return files_.erase(path) != 0 ? 0 : -ENOENT;
  }
  int exists(const char* path) override {
    return files_.count(path) != 0 || dirs_.count(path) != 0 ? 1 : 0;
  }
  int mkdir(const char* path) override {
    if (dirs_.count(path) != 0) return 0;
    if (cut()) return -EROFS;
    if (dirs_.count(parent(path)) == 0) return -ENOENT;
    add_dir(path);
    return 0;
  }
  int fsync_dir(const char* dir) override { return dirs_.count(dir) != 0 ? 0 : -ENOENT; }
  int stat_id(const char* path, FileId& out) override {
    if (const auto d = dirs_.find(path); d != dirs_.end()) {
      out = {1, d->second, 2};
      return 0;
    }
    const auto it = files_.find(path);
    if (it == files_.end()) return -ENOENT;
    out = {1, it->second->ino, 1};
    return 0;
  }
  int list_dir(const char* dir, ListVisit visit, void* ctx) override {
    if (dirs_.count(dir) == 0) return -ENOENT;
    for (const std::string& name : list(dir)) visit(ctx, name.c_str());
    for (const auto& [name, ino] : dirs_) {
      if (!name.empty() && parent(name) == dir)
        visit(ctx, name.substr(std::string(dir).size() + 1).c_str());
    }
    return 0;
  }
  int fstat_id(int fd, FileId& out) override {
    Fd* f = find(fd);
    if (f == nullptr) return -EBADF;
    if (!f->node) return -EBADF;
    bool linked = false;
    for (const auto& [name, node] : files_) linked |= node == f->node;
    out = {1, f->node->ino, linked ? 1u : 0u};
    return 0;
  }

 private:
  struct Node {
    std::vector<std::uint8_t> data;
    std::uint64_t ino = 0;
  };
  struct Fd {
    std::shared_ptr<Node> node;
    std::size_t offset = 0;
    bool append = false;
    bool writable = false;
  };
  static std::string parent(const std::string& p) {
    const auto slash = p.rfind('/');
    return slash == std::string::npos ? std::string() : p.substr(0, slash);
  }
  int add_fd(std::shared_ptr<Node> node, bool append, bool writable) {
    const int fd = next_fd_++;
    fds_[fd] = Fd{std::move(node), 0, append, writable};
    return fd;
  }
  Fd* find(int fd) {
    const auto it = fds_.find(fd);
    return it == fds_.end() ? nullptr : &it->second;
  }

  std::map<std::string, std::shared_ptr<Node>> files_;
  std::map<std::string, std::uint64_t> dirs_;
  std::map<int, Fd> fds_;
  std::uint64_t next_ino_ = 100;
  int next_fd_ = 3;
};

}  // namespace fg::io::testing
