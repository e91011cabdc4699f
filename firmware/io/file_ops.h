// The few POSIX file operations the coverage store uses, behind an interface so tests can
// inject failing writes (disk full, EIO) without root or a full file system.
#pragma once

#include <cstddef>
#include <cstdint>

namespace fg::io {

/// Every call returns >= 0 on success and -errno on failure; it never throws and never
/// allocates (beyond what the kernel does). Cost: one system call each.
class FileOps {
 public:
  virtual ~FileOps() = default;
  virtual int open(const char* path, int flags, unsigned mode) = 0;   ///< fd
  virtual std::int64_t read(int fd, void* buf, std::size_t n) = 0;    ///< bytes read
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
};

}  // namespace fg::io
