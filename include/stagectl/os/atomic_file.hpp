#pragma once
// Files replaced atomically: a reader (or a restart after a power cut) sees the old content
// or the new, never a part. From_non_rt only (file system calls, allocation, exceptions).
//
// write_file_atomic(path, bytes): writes `path.tmp` in the same directory, fsyncs it, renames
// it over `path` and fsyncs the directory, so that the rename itself survives a power cut
// (rename(2) is atomic against a crash on POSIX file systems; without the directory fsync the
// new name may be lost while the old data is already gone on some file systems).

#include <functional>
#include <stdexcept>
#include <string>
#include <string_view>

namespace stagectl {

class AtomicFileError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// The step a test may stop the write at (a simulated power cut: the hook throws, and the
// function leaves the file system as it is at that point, the temporary file included).
enum class AtomicWriteStep { kWritten, kSynced, kRenamed };

// Throws AtomicFileError naming the path and the failed call (errno text).
void write_file_atomic(const std::string& path, std::string_view bytes,
                       const std::function<void(AtomicWriteStep)>& test_hook = {});

// The temporary file write_file_atomic uses for `path`.
std::string atomic_temp_path(const std::string& path);

// The whole file; throws AtomicFileError when it cannot be read.
std::string read_file(const std::string& path);

}  // namespace stagectl
