// The few POSIX file operations the coverage and tile stores use, behind an interface so tests can
// inject failing writes (disk full, EIO) without root or a full file system.
#pragma once

#include <cstddef>
#include <cstdint>

namespace fg::io {

/// Which file (or directory) a name or descriptor refers to: st_dev / st_ino, and its link
/// count (0 once a still-open file has been removed).
struct FileId {
  std::uint64_t device = 0;
  std::uint64_t inode = 0;
  std::uint64_t links = 0;
  bool same_file(const FileId& o) const { return device == o.device && inode == o.inode; }
};

/// Every call returns >= 0 on success and -errno on failure; it never throws and never
/// allocates (beyond what the kernel does). Cost: one system call each.
class FileOps {
 public:
  virtual ~FileOps() = default;
  virtual int open(const char* path, int flags, unsigned mode) = 0;        ///< fd
  virtual std::int64_t read(int fd, void* buf, std::size_t n) = 0;         ///< bytes read
  virtual std::int64_t write(int fd, const void* buf, std::size_t n) = 0;  ///< bytes written
  virtual int fsync(int fd) = 0;
  virtual int ftruncate(int fd, std::int64_t length) = 0;
  virtual int close(int fd) = 0;
  virtual int rename(const char* from, const char* to) = 0;
  virtual int unlink(const char* path) = 0;
  virtual int exists(const char* path) = 0;  ///< 1 exists, 0 does not
  virtual int mkdir(const char* path) = 0;   ///< 0 also when it already exists
  /// open(O_RDONLY|O_DIRECTORY) + fsync + close: makes a rename in `dir` durable.
  virtual int fsync_dir(const char* dir) = 0;
  /// stat / fstat: the identity of a path or an open descriptor.
  virtual int stat_id(const char* path, FileId& out) = 0;
  virtual int fstat_id(int fd, FileId& out) = 0;
  /// Calls visit(ctx, name) for every entry of `dir` but "." and ".." (start-up: opendir may
  /// allocate); 0 or -errno.
  using ListVisit = void (*)(void* ctx, const char* name);
  virtual int list_dir(const char* dir, ListVisit visit, void* ctx) = 0;
};

/// The real thing (retries EINTR).
class PosixFileOps : public FileOps {
 public:
  int open(const char* path, int flags, unsigned mode) override;
  std::int64_t read(int fd, void* buf, std::size_t n) override;
  std::int64_t write(int fd, const void* buf, std::size_t n) override;
  int fsync(int fd) override;
  int ftruncate(int fd, std::int64_t length) override;
  int close(int fd) override;
  int rename(const char* from, const char* to) override;
  int unlink(const char* path) override;
  int exists(const char* path) override;
  int mkdir(const char* path) override;
  int fsync_dir(const char* dir) override;
  int stat_id(const char* path, FileId& out) override;
  int fstat_id(int fd, FileId& out) override;
  int list_dir(const char* dir, ListVisit visit, void* ctx) override;
};

}  // namespace fg::io
