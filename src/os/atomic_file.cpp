#include "stagectl/os/atomic_file.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <fstream>
#include <sstream>

namespace stagectl {

namespace {

[[noreturn]] void fail(const std::string& what, const std::string& path, int error) {
  throw AtomicFileError(what + " '" + path + "': " + std::strerror(error));
}

class Fd {
 public:
  explicit Fd(int fd) : fd_(fd) {}
  ~Fd() {
    if (fd_ >= 0) ::close(fd_);
  }
  Fd(const Fd&) = delete;
  Fd& operator=(const Fd&) = delete;
  int get() const { return fd_; }
  // Closes now and reports the error (a deferred write error shows up at close on NFS).
  int release_close() {
    const int rc = ::close(fd_);
    fd_ = -1;
    return rc;
  }

 private:
  int fd_;
};

std::string directory_of(const std::string& path) {
  const auto slash = path.find_last_of('/');
  if (slash == std::string::npos) return ".";
  if (slash == 0) return "/";
  return path.substr(0, slash);
}

}  // namespace

std::string atomic_temp_path(const std::string& path) {
  return path + ".tmp";
}

void write_file_atomic(const std::string& path, std::string_view bytes,
                       const std::function<void(AtomicWriteStep)>& test_hook) {
  const std::string temp = atomic_temp_path(path);
  {
    Fd fd(::open(temp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644));
    if (fd.get() < 0) fail("cannot create", temp, errno);
    std::size_t done = 0;
    while (done < bytes.size()) {
      const ssize_t n = ::write(fd.get(), bytes.data() + done, bytes.size() - done);
      if (n < 0) {
        if (errno == EINTR) continue;
        fail("cannot write", temp, errno);
      }
      done += static_cast<std::size_t>(n);
    }
    if (test_hook) test_hook(AtomicWriteStep::kWritten);
    if (::fsync(fd.get()) != 0) fail("cannot fsync", temp, errno);
    if (fd.release_close() != 0) fail("cannot close", temp, errno);
  }
  if (test_hook) test_hook(AtomicWriteStep::kSynced);
  if (::rename(temp.c_str(), path.c_str()) != 0) fail("cannot rename over", path, errno);
  if (test_hook) test_hook(AtomicWriteStep::kRenamed);
  const std::string dir = directory_of(path);
  Fd dir_fd(::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC));
  if (dir_fd.get() < 0) fail("cannot open the directory", dir, errno);
  if (::fsync(dir_fd.get()) != 0) fail("cannot fsync the directory", dir, errno);
}

std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) fail("cannot read", path, errno);
  std::ostringstream out;
  out << in.rdbuf();
  if (in.bad()) fail("cannot read", path, errno);
  return out.str();
}

}  // namespace stagectl
