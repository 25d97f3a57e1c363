#pragma once
// Bounded file sets on disk: a daemon that runs for months writes one trace capture per fault
// and per trigger, and a full disk would stop what matters more (learned state, logs).
// From_non_rt only (file system calls, allocation).

#include <cstddef>
#include <string>
#include <string_view>
#include <vector>

namespace stagectl {

// Keeps the `keep` newest regular files in `dir` whose names start with `prefix` and end with
// `suffix` (newest by modification time; equal times by name) and removes the others. Other
// files are never touched, write_file_atomic's `.tmp` files included when `suffix` is not
// ".tmp". Returns the paths removed. A file that cannot be examined or removed (gone meanwhile,
// no permission) is left and skipped, and a missing directory removes nothing: pruning must
// never fail the write that called it.
std::vector<std::string> remove_all_but_newest(const std::string& dir, std::string_view prefix,
                                               std::string_view suffix, std::size_t keep);

}  // namespace stagectl
