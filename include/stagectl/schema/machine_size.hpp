#pragma once
// The size of a machine, a fact every layer that holds per-axis arrays shares (the coordinated
// planner in trajectory, the map in kinematics, the machine session): in the lowest layer, so
// that each includes it without an edge up the layers.

#include <cstddef>

namespace stagectl {

// The most axes (and drives) a machine has: the length of the fixed arrays that keep the
// coordinated planner, the coordinated stop and the loop's per-axis steps allocation-free.
inline constexpr std::size_t kMaxAxes = 8;

}  // namespace stagectl
