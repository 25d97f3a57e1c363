// remove_all_but_newest: of the files matching a prefix and a suffix, the `keep` newest by
// modification time stay and the others go; files that do not match, directories, and a
// missing directory are left alone.

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <set>
#include <string>
#include <vector>

#include "stagectl/os/file_retention.hpp"

namespace stagectl {
namespace {

namespace fs = std::filesystem;

fs::path scratch(const std::string& name) {
  const auto dir = fs::temp_directory_path() /
                   ("stagectl-test-retention-" + name + "-" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

// A file whose modification time is `age_s` seconds before now: the order of ages, not of
// names or of creation, is what the retention must follow.
void make_file(const fs::path& path, int age_s) {
  std::ofstream(path) << "x";
  fs::last_write_time(path, fs::file_time_type::clock::now() - std::chrono::seconds(age_s));
}

std::set<std::string> names_in(const fs::path& dir) {
  std::set<std::string> out;
  for (const auto& e : fs::directory_iterator(dir)) out.insert(e.path().filename().string());
  return out;
}

TEST(FileRetention, KeepsTheNewestByModificationTimeNotByName) {
  const fs::path dir = scratch("newest");
  // Names sort the other way round from the ages.
  make_file(dir / "trace-capture-a.csv", 10);
  make_file(dir / "trace-capture-b.csv", 40);
  make_file(dir / "trace-capture-c.csv", 20);
  make_file(dir / "trace-capture-d.csv", 30);
  const std::vector<std::string> removed =
      remove_all_but_newest(dir.string(), "trace-capture-", ".csv", 2);
  EXPECT_EQ(removed.size(), 2u);
  EXPECT_EQ(names_in(dir), (std::set<std::string>{"trace-capture-a.csv", "trace-capture-c.csv"}));
  fs::remove_all(dir);
}

TEST(FileRetention, LeavesOtherFilesAndDirectoriesAlone) {
  const fs::path dir = scratch("others");
  make_file(dir / "trace-capture-old.csv", 100);
  make_file(dir / "trace-capture-new.csv", 1);
  make_file(dir / "trace-capture-older.csv.tmp", 200);  // write_file_atomic's temporary
  make_file(dir / "theta.json", 300);
  make_file(dir / "my-trace-capture-x.csv", 300);
  fs::create_directories(dir / "trace-capture-dir.csv");
  fs::last_write_time(dir / "trace-capture-dir.csv",
                      fs::file_time_type::clock::now() - std::chrono::seconds(500));
  const std::vector<std::string> removed =
      remove_all_but_newest(dir.string(), "trace-capture-", ".csv", 1);
  ASSERT_EQ(removed.size(), 1u);
  EXPECT_EQ(fs::path(removed[0]).filename(), "trace-capture-old.csv");
  EXPECT_EQ(names_in(dir), (std::set<std::string>{
                               "trace-capture-new.csv", "trace-capture-older.csv.tmp", "theta.json",
                               "my-trace-capture-x.csv", "trace-capture-dir.csv"}));
  fs::remove_all(dir);
}

TEST(FileRetention, AtOrBelowTheCountRemovesNothing) {
  const fs::path dir = scratch("few");
  make_file(dir / "trace-capture-1.csv", 3);
  make_file(dir / "trace-capture-2.csv", 2);
  EXPECT_TRUE(remove_all_but_newest(dir.string(), "trace-capture-", ".csv", 2).empty());
  EXPECT_TRUE(remove_all_but_newest(dir.string(), "trace-capture-", ".csv", 5).empty());
  EXPECT_EQ(names_in(dir).size(), 2u);
  fs::remove_all(dir);
}

TEST(FileRetention, AMissingDirectoryRemovesNothingAndDoesNotThrow) {
  const fs::path dir = scratch("missing");
  fs::remove_all(dir);
  std::vector<std::string> removed;
  EXPECT_NO_THROW(removed = remove_all_but_newest(dir.string(), "trace-capture-", ".csv", 0));
  EXPECT_TRUE(removed.empty());
}

}  // namespace
}  // namespace stagectl
