#include "stagectl/os/file_retention.hpp"

#include <algorithm>
#include <filesystem>
#include <system_error>
#include <tuple>

namespace stagectl {

std::vector<std::string> remove_all_but_newest(const std::string& dir, std::string_view prefix,
                                               std::string_view suffix, std::size_t keep) {
  namespace fs = std::filesystem;
  struct Candidate {
    fs::file_time_type written;
    std::string name;
    fs::path path;
  };
  std::vector<Candidate> candidates;
  std::error_code ec;
  fs::directory_iterator it(dir, ec);
  if (ec) return {};
  for (const fs::directory_entry& entry : it) {
    const std::string name = entry.path().filename().string();
    const bool matches = name.size() >= prefix.size() + suffix.size() && name.starts_with(prefix) &&
                         name.ends_with(suffix);
    if (!matches || !entry.is_regular_file(ec) || ec) continue;
    const fs::file_time_type written = entry.last_write_time(ec);
    if (ec) continue;
    candidates.push_back({written, name, entry.path()});
  }
  if (candidates.size() <= keep) return {};
  std::sort(candidates.begin(), candidates.end(), [](const Candidate& a, const Candidate& b) {
    return std::tie(a.written, a.name) > std::tie(b.written, b.name);
  });
  std::vector<std::string> removed;
  for (std::size_t i = keep; i < candidates.size(); ++i) {
    if (fs::remove(candidates[i].path, ec) && !ec) removed.push_back(candidates[i].path.string());
  }
  return removed;
}

}  // namespace stagectl
