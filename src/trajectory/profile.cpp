#include "stagectl/trajectory/profile.hpp"

#include <algorithm>
#include <cmath>
#include <random>
#include <stdexcept>
#include <string>
#include <utility>

namespace stagectl {
namespace {

[[noreturn]] void fail(const std::string& what) {
  throw std::invalid_argument("profile: " + what);
}

void require_finite(double value, const char* name) {
  if (!std::isfinite(value)) fail(std::string(name) + " must be finite");
}

// Portable mapping of a raw 64-bit word to [0, 1): the top 53 bits scaled by 2^-53. The std
// distributions are implementation-defined; this is not, so a seed gives the same profile
// with every standard library.
double unit_interval(std::uint64_t word) {
  return static_cast<double>(word >> 11) * 0x1.0p-53;
}

std::vector<MoveCommand> generate_random(const RandomProfileSpec& r, double start_position) {
  if (r.count < 0) fail("random.count must be >= 0");
  require_finite(r.min_distance, "random.min_distance");
  require_finite(r.max_distance, "random.max_distance");
  require_finite(r.min_dwell, "random.min_dwell");
  require_finite(r.max_dwell, "random.max_dwell");
  require_finite(r.limit, "random.limit");
  if (r.min_distance < 0.0 || r.min_distance > r.max_distance) {
    fail("random distances need 0 <= min_distance <= max_distance");
  }
  if (r.log_uniform && !(r.min_distance > 0.0)) {
    fail("random.log_uniform needs min_distance > 0");
  }
  if (r.min_dwell < 0.0 || r.min_dwell > r.max_dwell) {
    fail("random dwells need 0 <= min_dwell <= max_dwell");
  }
  if (!(r.limit > 0.0)) fail("random.limit must be > 0 (every target stays within ±limit)");
  if (std::abs(start_position) > r.limit) {
    fail("start_position " + std::to_string(start_position) + " is outside ±random.limit " +
         std::to_string(r.limit));
  }

  std::mt19937_64 rng(r.seed);
  std::vector<MoveCommand> out;
  out.reserve(static_cast<std::size_t>(r.count));
  double position = start_position;
  const double log_ratio = r.log_uniform ? std::log(r.max_distance / r.min_distance) : 0.0;
  for (int i = 0; i < r.count; ++i) {
    // Three draws per move, always in this order (docs/planner.md, §8).
    const double u_dist = unit_interval(rng());
    const bool negative = (rng() >> 63) != 0;
    const double u_dwell = unit_interval(rng());

    const double distance = r.log_uniform
                                ? r.min_distance * std::exp(u_dist * log_ratio)
                                : r.min_distance + (r.max_distance - r.min_distance) * u_dist;
    double sign = negative ? -1.0 : 1.0;
    double target = position + sign * distance;
    if (std::abs(target) > r.limit) {
      sign = -sign;  // try the other direction first: keeps the drawn distance
      target = position + sign * distance;
    }
    if (std::abs(target) > r.limit) {
      // Neither direction fits (distance > limit + |position|): clip to the limit on the side
      // with more room, which gives the longest admissible move.
      target = position >= 0.0 ? -r.limit : r.limit;
    }
    MoveCommand cmd;
    cmd.target = target;
    cmd.dwell = r.min_dwell + (r.max_dwell - r.min_dwell) * u_dwell;
    out.push_back(cmd);
    position = target;
  }
  return out;
}

}  // namespace

std::vector<MoveCommand> expand_profile(const ProfileSpec& spec) {
  if (spec.repeat < 1) fail("repeat must be >= 1, got " + std::to_string(spec.repeat));
  require_finite(spec.start_position, "start_position");
  require_finite(spec.initial_dwell, "initial_dwell");
  if (spec.initial_dwell < 0.0) fail("initial_dwell must be >= 0");
  if (spec.random && !spec.moves.empty()) {
    fail("give either an explicit moves list or random, not both");
  }
  std::vector<MoveCommand> once =
      spec.random ? generate_random(*spec.random, spec.start_position) : spec.moves;
  for (std::size_t i = 0; i < once.size(); ++i) {
    const std::string where = "moves[" + std::to_string(i) + "]";
    if (!std::isfinite(once[i].target)) fail(where + ".to must be finite");
    if (!std::isfinite(once[i].dwell) || once[i].dwell < 0.0) {
      fail(where + ".dwell must be finite and >= 0");
    }
  }
  std::vector<MoveCommand> out;
  out.reserve(once.size() * static_cast<std::size_t>(spec.repeat));
  for (int r = 0; r < spec.repeat; ++r) out.insert(out.end(), once.begin(), once.end());
  return out;
}

SetpointSchedule::SetpointSchedule(const ProfileSpec& spec, const MotionBounds& default_bounds)
    : start_position_(spec.start_position) {
  const std::vector<MoveCommand> commands = expand_profile(spec);
  moves_.reserve(commands.size());
  double t = spec.initial_dwell;
  double position = spec.start_position;
  for (const MoveCommand& cmd : commands) {
    ScheduledMove sm;
    sm.start_time = t;
    // Move::plan validates the (possibly overridden) bounds and throws with a clear message.
    sm.move = Move::plan(position, cmd.target - position, cmd.bounds.value_or(default_bounds));
    sm.dwell = cmd.dwell;
    t += sm.move.duration() + sm.dwell;
    // Chain from end() (not the commanded target) so the set-point is continuous even when
    // start + (target - start) rounds differently from target.
    position = sm.move.end();
    moves_.push_back(sm);
  }
  duration_ = t;
}

SetpointSchedule::SetpointSchedule(double start_position, std::vector<ScheduledMove> moves,
                                   double duration)
    : moves_(std::move(moves)), start_position_(start_position), duration_(duration) {
  require_finite(start_position, "start_position");
  double free_from = 0.0;  // when the previous move's dwell ends
  for (std::size_t i = 0; i < moves_.size(); ++i) {
    const ScheduledMove& m = moves_[i];
    if (!std::isfinite(m.start_time) || !(m.start_time >= free_from)) {
      fail("moves[" + std::to_string(i) + "] starts at " + std::to_string(m.start_time) +
           " s, before the previous move and dwell end (" + std::to_string(free_from) + " s)");
    }
    if (!std::isfinite(m.dwell) || m.dwell < 0.0) {
      fail("moves[" + std::to_string(i) + "].dwell must be finite and >= 0");
    }
    // The association of the constructor from a ProfileSpec, so that its times pass exactly.
    free_from = m.start_time + (m.move.duration() + m.dwell);
  }
  if (!(duration_ >= free_from)) {
    fail("duration " + std::to_string(duration_) + " s ends before the last move and dwell (" +
         std::to_string(free_from) + " s)");
  }
}

int SetpointSchedule::move_index_at(double t) const {
  if (std::isnan(t)) return -1;
  // Last move with start_time <= t; std::upper_bound on a vector allocates nothing.
  const auto it =
      std::upper_bound(moves_.begin(), moves_.end(), t,
                       [](double time, const ScheduledMove& m) { return time < m.start_time; });
  return static_cast<int>(it - moves_.begin()) - 1;
}

SetpointSample SetpointSchedule::sample(double t) const {
  const int i = move_index_at(t);
  if (i < 0) {
    SetpointSample rest;
    rest.position = start_position_;
    return rest;
  }
  const ScheduledMove& m = moves_[static_cast<std::size_t>(i)];
  return m.move.sample(t - m.start_time);
}

bool SetpointSchedule::moving_at(double t) const {
  const int i = move_index_at(t);
  if (i < 0) return false;
  const ScheduledMove& m = moves_[static_cast<std::size_t>(i)];
  return t - m.start_time < m.move.duration();
}

}  // namespace stagectl
