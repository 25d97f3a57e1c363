#pragma once
// A profile: a sequence of absolute moves with dwell, explicit or seeded-random, repeated.
// The schedule is built at configuration time; sampling it is real-time safe.

#include <cstdint>
#include <optional>
#include <vector>

#include "stagectl/trajectory/planner.hpp"

namespace stagectl {

struct MoveCommand {
  double target = 0.0;                 // absolute [m]
  double dwell = 0.0;                  // rest after the move [s]
  std::optional<MotionBounds> bounds;  // per-move override of trajectory: bounds
};

// A seeded random sequence of moves (docs/planner.md, §8). Per move, in this order, three
// raw draws from std::mt19937_64(seed): the distance (uniform in [min_distance,
// max_distance], or log-uniform if log_uniform), the sign (top bit), the dwell (uniform in
// [min_dwell, max_dwell]). Raw 64-bit words map to [0, 1) as (w >> 11) * 2^-53, so the
// sequence is identical on every standard library. A target outside ±limit takes the other
// sign; if both signs leave ±limit, the target is clipped to the limit on the side with more
// room (-limit from a position >= 0, else +limit).
struct RandomProfileSpec {
  int count = 0;
  double min_distance = 0.0;
  double max_distance = 0.0;
  double min_dwell = 0.0;
  double max_dwell = 0.0;
  std::uint64_t seed = 1;
  double limit = 0.0;        // every target within ±limit; must be > 0
  bool log_uniform = false;  // distance log-uniform instead of uniform (needs min_distance > 0)
};

struct ProfileSpec {
  std::vector<MoveCommand> moves;           // explicit list, or
  std::optional<RandomProfileSpec> random;  // a seeded random generator
  int repeat = 1;
  double start_position = 0.0;
  double initial_dwell = 0.0;  // rest before the first move [s]
};

// Expands random/repeat into the explicit list of moves (deterministic for a seed). The list
// (explicit or generated once) is repeated `repeat` times as is: absolute targets, so every
// repetition after the first starts from the previous repetition's last target.
// Throws std::invalid_argument for an invalid spec (both moves and random, repeat < 1,
// non-finite values, negative dwell, min > max, non-positive limit, ...).
std::vector<MoveCommand> expand_profile(const ProfileSpec& spec);

struct ScheduledMove {
  double start_time = 0.0;  // [s] since the profile began
  Move move;
  double dwell = 0.0;
};

// The timed schedule of a profile. sample() is real-time safe once constructed.
class SetpointSchedule {
 public:
  SetpointSchedule() = default;
  SetpointSchedule(const ProfileSpec& spec, const MotionBounds& default_bounds);
  // A schedule of moves already planned and timed (one axis of a MachineSchedule): starts at
  // start_position, holds the last move's end() from `duration` [s] on. Throws
  // std::invalid_argument unless the start times are finite and each move begins after the
  // previous one's move and dwell, and duration is at least the last move's end of dwell.
  SetpointSchedule(double start_position, std::vector<ScheduledMove> moves, double duration);

  // Moves are planned back to back from spec.start_position: move i starts at the end() of
  // move i-1 and at start_time = initial_dwell + Σ_{k<i} (duration_k + dwell_k).
  // Throws std::invalid_argument for an invalid spec or bounds.

  // Set-point at time t [s] since the profile start; holds the final position afterwards.
  // O(log n) binary search over start times; allocates nothing (real-time safe).
  SetpointSample sample(double t) const;
  // Index of the move active at t (moving or dwelling after it), or -1 before the first.
  int move_index_at(double t) const;
  // True while t is inside a move's [start_time, start_time + duration).
  bool moving_at(double t) const;
  double duration() const { return duration_; }
  const std::vector<ScheduledMove>& moves() const { return moves_; }
  double start_position() const { return start_position_; }

 private:
  std::vector<ScheduledMove> moves_;
  double start_position_ = 0.0;
  double duration_ = 0.0;
};

}  // namespace stagectl
