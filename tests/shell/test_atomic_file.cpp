// Atomic replacement (os/atomic_file.hpp) with the learned θ's file: a power cut simulated
// after the temporary file is written, or after it is synced (before the rename), leaves the
// old file byte for byte and loadable; once renamed, the new file is the one; a failed write
// names the path.

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <string>

#include "stagectl/io/config_loader.hpp"
#include "stagectl/io/theta_store.hpp"
#include "stagectl/os/atomic_file.hpp"
#include "support/daemon_fixture.hpp"

namespace stagectl {
namespace {

namespace fs = std::filesystem;

struct PowerCut {};

class TempDir {
 public:
  TempDir() {
    char tmpl[] = "/tmp/stagectl-atomic-XXXXXX";
    path_ = ::mkdtemp(tmpl);
  }
  ~TempDir() { fs::remove_all(path_); }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

std::string theta_file(const ControllerConfig& c, const Theta& theta, std::int64_t cycle) {
  ThetaRecord r;
  r.theta = theta;
  r.cycle = cycle;
  r.saved_utc = "2026-12-17T19:30:00Z";
  r.saved_by = "interval";
  r.config_source = c.source;
  r.fingerprint = theta_fingerprint(c);
  return format_theta_file(r);
}

TEST(AtomicFile, WritesAndReplaces) {
  TempDir dir;
  const std::string path = dir.path() + "/f";
  write_file_atomic(path, "one");
  EXPECT_EQ(read_file(path), "one");
  write_file_atomic(path, "two, longer");
  EXPECT_EQ(read_file(path), "two, longer");
  EXPECT_FALSE(fs::exists(atomic_temp_path(path)));
}

TEST(AtomicFile, PowerCutBeforeTheRenameLeavesTheOldFileIntactAndLoadable) {
  const ControllerConfig c = load_controller_config(test::source("config/three-body.yaml"));
  const Theta old_theta = {0.0, -0.0812, 0.0, -4.1e-7};
  const Theta new_theta = {0.0, -0.0799, 0.0, -4.3e-7};
  for (const AtomicWriteStep cut : {AtomicWriteStep::kWritten, AtomicWriteStep::kSynced}) {
    TempDir dir;
    const std::string path = dir.path() + "/theta.json";
    const std::string old_bytes = theta_file(c, old_theta, 1000);
    write_file_atomic(path, old_bytes);
    EXPECT_THROW(write_file_atomic(path, theta_file(c, new_theta, 2000),
                                   [&](AtomicWriteStep step) {
                                     if (step == cut) throw PowerCut{};
                                   }),
                 PowerCut);
    // The old file as it was, and it loads with its θ; the half-done temporary is beside it.
    EXPECT_EQ(read_file(path), old_bytes);
    const ThetaLoad load = load_theta_file(path, c);
    ASSERT_EQ(load.outcome, ThetaLoad::Outcome::kLoaded) << load.refused;
    EXPECT_EQ(load.record->theta, old_theta);
    EXPECT_EQ(load.record->cycle, 1000);
    EXPECT_TRUE(fs::exists(atomic_temp_path(path)));
    // The next save after the restart goes through over the stale temporary.
    write_file_atomic(path, theta_file(c, new_theta, 3000));
    EXPECT_EQ(load_theta_file(path, c).record->cycle, 3000);
  }
}

TEST(AtomicFile, ACutAfterTheRenameHasTheNewFile) {
  const ControllerConfig c = load_controller_config(test::source("config/three-body.yaml"));
  TempDir dir;
  const std::string path = dir.path() + "/theta.json";
  write_file_atomic(path, theta_file(c, {0.0, -0.08, 0.0, 0.0}, 1));
  EXPECT_THROW(write_file_atomic(path, theta_file(c, {0.0, -0.07, 0.0, 0.0}, 2),
                                 [](AtomicWriteStep step) {
                                   if (step == AtomicWriteStep::kRenamed) throw PowerCut{};
                                 }),
               PowerCut);
  EXPECT_EQ(load_theta_file(path, c).record->cycle, 2);
}

TEST(AtomicFile, FailuresNameThePath) {
  try {
    write_file_atomic("/nonexistent-stagectl-dir/theta.json", "x");
    FAIL() << "no error";
  } catch (const AtomicFileError& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent-stagectl-dir/theta.json.tmp"),
              std::string::npos)
        << e.what();
  }
  EXPECT_THROW(read_file("/nonexistent-stagectl-dir/theta.json"), AtomicFileError);
}

}  // namespace
}  // namespace stagectl
