#include "io/file_ops.h"

#include <dirent.h>
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>

namespace fg::io {
namespace {

int result(int r) { return r < 0 ? -errno : r; }
std::int64_t result64(ssize_t r) { return r < 0 ? -static_cast<std::int64_t>(errno) : r; }

}  // namespace

int PosixFileOps::open(const char* path, int flags, unsigned mode) {
  int r;
  do {
    r = ::open(path, flags | O_CLOEXEC, static_cast<mode_t>(mode));
  } while (r < 0 && errno == EINTR);
  return result(r);
}

std::int64_t PosixFileOps::read(int fd, void* buf, std::size_t n) {
  ssize_t r;
  do {
    r = ::read(fd, buf, n);
  } while (r < 0 && errno == EINTR);
  return result64(r);
}

std::int64_t PosixFileOps::write(int fd, const void* buf, std::size_t n) {
  ssize_t r;
  do {
    r = ::write(fd, buf, n);
  } while (r < 0 && errno == EINTR);
  return result64(r);
}

int PosixFileOps::fsync(int fd) { return result(::fsync(fd)); }
int PosixFileOps::ftruncate(int fd, std::int64_t length) {
  return result(::ftruncate(fd, static_cast<off_t>(length)));
}
int PosixFileOps::close(int fd) { return result(::close(fd)); }
int PosixFileOps::rename(const char* from, const char* to) { return result(std::rename(from, to)); }
int PosixFileOps::unlink(const char* path) { return result(::unlink(path)); }

int PosixFileOps::exists(const char* path) {
  struct stat st;
  if (::stat(path, &st) == 0) return 1;
  return errno == ENOENT ? 0 : -errno;
}

int PosixFileOps::mkdir(const char* path) {
  if (::mkdir(path, 0755) == 0 || errno == EEXIST) return 0;
  return -errno;
}

namespace {
FileId id_of(const struct stat& st) {
  return {static_cast<std::uint64_t>(st.st_dev), static_cast<std::uint64_t>(st.st_ino),
          static_cast<std::uint64_t>(st.st_nlink)};
}
}  // namespace

int PosixFileOps::stat_id(const char* path, FileId& out) {
  struct stat st;
  if (::stat(path, &st) != 0) return -errno;
  out = id_of(st);
  return 0;
}

int PosixFileOps::fstat_id(int fd, FileId& out) {
  struct stat st;
  if (::fstat(fd, &st) != 0) return -errno;
  out = id_of(st);
  return 0;
}

int PosixFileOps::fsync_dir(const char* dir) {
  const int fd = open(dir, O_RDONLY | O_DIRECTORY, 0);
  if (fd < 0) return fd;
  const int r = fsync(fd);
  ::close(fd);
  return r;
}

int PosixFileOps::list_dir(const char* dir, ListVisit visit, void* ctx) {
  DIR* d = ::opendir(dir);
  if (d == nullptr) return -errno;
  errno = 0;
  while (const dirent* e = ::readdir(d)) {
    if (e->d_name[0] == '.' && (e->d_name[1] == 0 || (e->d_name[1] == '.' && e->d_name[2] == 0)))
      continue;
    visit(ctx, e->d_name);
  }
  const int r = errno != 0 ? -errno : 0;
  ::closedir(d);
  return r;
}

}  // namespace fg::io
