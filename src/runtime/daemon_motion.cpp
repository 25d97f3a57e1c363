#include "daemon_motion.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <thread>

#include "stagectl/io/config_loader.hpp"
#include "stagectl/io/travel_check.hpp"
#include "stagectl/schema/field.hpp"
#include "stagectl/trajectory/travel.hpp"

namespace stagectl {

namespace {

// Six digits for a position, unless they would print a limit itself (as the start-up travel
// check prints them, io/travel_check.cpp).
std::string position_text(double x, const MachineSettings& m) {
  const std::string six = schema::approx(x);
  return six == schema::num(m.travel_min) || six == schema::num(m.travel_max) ? schema::num(x)
                                                                              : six;
}

}  // namespace

DaemonMotion::DaemonMotion(Daemon& daemon, Daemon::Impl& impl)
    : daemon_(daemon), d_(impl), machine_(impl.session->loop().machine()) {
  const ControllerConfig& config = d_.options.config;
  limits_where_ = config.limits_location.empty()
                      ? (config.source.empty() ? std::string("<config>") : config.source)
                      : config.limits_location;
  d_.handlers.add("move", [this](const ControlArgs& a) {
    std::optional<double> velocity;
    if (a.contains("velocity")) velocity = a.at("velocity").get<double>();
    return move_to(a.at("to").get<double>(), velocity);
  });
  d_.handlers.add("profile", [this](const ControlArgs& a) {
    return play_profile(a.at("file").get<std::string>());
  });
  d_.handlers.add("stop", [this](const ControlArgs&) { return stop_motion(); });
}

DaemonMotion::~DaemonMotion() = default;

void DaemonMotion::begin() {}

void DaemonMotion::tick(std::chrono::steady_clock::time_point) {
  // Never wait here: a request may hold the lock while it waits for the loop's answer, and the
  // supervisor feeds the watchdog.
  std::unique_lock<std::mutex> lock(mutex_, std::try_to_lock);
  if (lock.owns_lock()) release_schedules();
}

void DaemonMotion::end(DaemonSummary&) {
  const std::lock_guard<std::mutex> lock(mutex_);
  schedules_.clear();  // every thread has stopped: nothing uses them
}

std::string DaemonMotion::outside_travel() const {
  return "outside limits.position [" + schema::num(machine_.travel_min) + ", " +
         schema::num(machine_.travel_max) + "] (" + limits_where_ + ")";
}

std::string DaemonMotion::refusal_text(CommandRefusal refusal) const {
  if (refusal == CommandRefusal::kOutsideTravel) return "target " + outside_travel();
  return std::string(command_refusal_text(refusal));
}

std::optional<std::string> DaemonMotion::not_ready() const {
  const RtStats& s = *d_.stats;
  if (!s.running.load(std::memory_order_relaxed) || s.finished.load(std::memory_order_relaxed)) {
    return std::string("the loop is not running");
  }
  if (s.safe_state.load(std::memory_order_relaxed)) {
    return refusal_text(CommandRefusal::kFaultLatched);
  }
  const auto state = static_cast<MachineState>(s.machine_state.load(std::memory_order_relaxed));
  if (state == MachineState::kStopping || state == MachineState::kStopHold ||
      state == MachineState::kDisabling) {
    return refusal_text(CommandRefusal::kDisabling);
  }
  if (state != MachineState::kEnabled) return refusal_text(CommandRefusal::kNotEnabled);
  if (machine_.end_cycle > 0) return refusal_text(CommandRefusal::kFiniteRun);
  switch (static_cast<MotionState>(s.motion_state.load(std::memory_order_relaxed))) {
    case MotionState::kIdle:
      break;
    case MotionState::kStartup:
      return refusal_text(CommandRefusal::kBusyStartup);
    case MotionState::kMoving:
      return refusal_text(CommandRefusal::kBusyMove);
    case MotionState::kProfile:
      return refusal_text(CommandRefusal::kBusyProfile);
    case MotionState::kHalting:
      return refusal_text(CommandRefusal::kBusyHalting);
  }
  if (!std::isfinite(s.motion_rest_position.load(std::memory_order_relaxed))) {
    return refusal_text(CommandRefusal::kNotEnabled);  // between two cycles of an enable
  }
  return std::nullopt;
}

std::uint32_t DaemonMotion::take_tag() {
  const std::uint32_t tag = next_tag_++;
  if (next_tag_ == 0) next_tag_ = 1;  // 0 means "no answer wanted"
  return tag;
}

std::optional<std::string> DaemonMotion::submit(LoopRequest& request) {
  if (request.tag == 0) request.tag = take_tag();
  {
    const std::lock_guard<std::mutex> lock(d_.command_mutex);
    if (!d_.commands->rt_push(request)) return std::string("the command queue is full");
  }
  const RtStats& s = *d_.stats;
  const auto deadline = std::chrono::steady_clock::now() + kAnswerTimeout;
  for (;;) {
    const std::uint64_t answer = s.motion_answer.load(std::memory_order_acquire);
    if ((answer >> 8) == request.tag) {
      const auto refusal = static_cast<CommandRefusal>(answer & 0xff);
      if (refusal == CommandRefusal::kNone) return std::nullopt;
      return refusal_text(refusal);
    }
    if (s.finished.load(std::memory_order_relaxed)) return std::string("the loop has stopped");
    if (std::chrono::steady_clock::now() > deadline) {
      return std::string("the loop did not answer within 2 s (the request stays queued)");
    }
    std::this_thread::sleep_for(std::chrono::microseconds(200));
  }
}

void DaemonMotion::release_schedules() {
  const RtStats& s = *d_.stats;
  // The answer first (acquire): a profile tag read after it is the one of that cycle or later,
  // so a schedule answered and not in use is never touched again.
  const std::uint64_t answered = s.motion_answer.load(std::memory_order_acquire) >> 8;
  const std::uint32_t in_use = s.motion_profile_tag.load(std::memory_order_acquire);
  std::erase_if(schedules_, [&](const HeldSchedule& h) {
    return std::uint64_t{h.tag} <= answered && h.tag != in_use;
  });
}

ControlOutcome DaemonMotion::move_to(double target, std::optional<double> velocity) {
  const std::lock_guard<std::mutex> lock(mutex_);
  const MotionBounds& trajectory = machine_.stop_bounds;  // the planner's bounds (the loop's)
  if (!std::isfinite(target)) return ControlOutcome::failure("target must be a finite number");
  const double v = velocity.value_or(trajectory.velocity);
  if (!std::isfinite(v) || !(v > 0.0) || !(v <= trajectory.velocity)) {
    return ControlOutcome::failure("velocity " + schema::num(v) + " m/s must be in (0, " +
                                   schema::num(trajectory.velocity) +
                                   "] m/s (trajectory.velocity)");
  }
  if (!(target >= machine_.travel_min && target <= machine_.travel_max)) {
    return ControlOutcome::failure("target " + position_text(target, machine_) + " m " +
                                   outside_travel());
  }
  if (auto why = not_ready()) return ControlOutcome::failure(*why);
  const double from = d_.stats->motion_rest_position.load(std::memory_order_relaxed);
  MotionBounds bounds = trajectory;
  bounds.velocity = v;
  Move move;
  try {
    move = Move::plan(from, target - from, bounds);
  } catch (const std::invalid_argument& e) {
    return ControlOutcome::failure(e.what());
  }
  // The loop plans this same move (same start, distance and bounds); every controlled stop
  // begun during it must come to rest inside the travel.
  if (const auto v_stop = check_move_travel(move, trajectory,
                                            TravelLimits{machine_.travel_min, machine_.travel_max});
      v_stop && v_stop->stop_overshoot) {
    return ControlOutcome::failure(
        "move to " + position_text(target, machine_) + " m: a controlled stop begun " +
        schema::approx(v_stop->time) + " s into the move comes to rest at " +
        position_text(v_stop->position, machine_) + " m, " + outside_travel());
  } else if (v_stop) {
    return ControlOutcome::failure("move to " + position_text(target, machine_) +
                                   " m: " + position_text(v_stop->position, machine_) + " m is " +
                                   outside_travel());
  }
  LoopRequest request(LoopCommand::kMove);
  request.from = from;
  request.target = target;
  request.velocity = v;
  if (auto why = submit(request)) return ControlOutcome::failure(*why);
  spdlog::info("move {}: from {} m to {} m at up to {} m/s ({} s)", request.tag,
               schema::approx(from), schema::approx(target), schema::num(v),
               schema::approx(move.duration()));
  ControlOutcome out;
  out.data["request"] = request.tag;
  out.data["from"] = from;
  out.data["to"] = target;
  out.data["velocity"] = v;
  out.data["duration_s"] = move.duration();
  out.data["peak_velocity"] = move.peaks().velocity;
  out.data["peak_acceleration"] = move.peaks().acceleration;
  return out;
}

ControlOutcome DaemonMotion::play_profile(const std::string& path) {
  const std::lock_guard<std::mutex> lock(mutex_);
  release_schedules();
  ProfileSpec spec;
  std::vector<MoveCommand> moves;
  try {
    spec = load_profile(path);  // ConfigError: file:line:column, key, what is allowed
    moves = expand_profile(spec);
  } catch (const ConfigError& e) {
    return ControlOutcome::failure(e.what());
  } catch (const std::exception& e) {
    return ControlOutcome::failure(path + ": " + e.what());
  }
  if (moves.empty()) return ControlOutcome::failure(path + ": the profile has no moves");
  if (auto why = not_ready()) return ControlOutcome::failure(*why);
  const double from = d_.stats->motion_rest_position.load(std::memory_order_relaxed);
  // As at start-up: the profile plays from its start, reached by an approach move (the
  // planner's bounds) when the stage rests farther than the start tolerance from it. The
  // approach's dwell is the profile's initial dwell.
  ProfileSpec played;
  played.start_position = from;
  const bool approach = std::fabs(spec.start_position - from) > machine_.start_tolerance;
  if (approach) {
    played.moves.push_back(MoveCommand{spec.start_position, spec.initial_dwell, std::nullopt});
  } else {
    played.initial_dwell = spec.initial_dwell;
  }
  played.moves.insert(played.moves.end(), moves.begin(), moves.end());
  std::unique_ptr<SetpointSchedule> schedule;
  try {
    schedule = std::make_unique<SetpointSchedule>(played, machine_.stop_bounds);
    check_profile_travel(d_.options.config, *schedule, path);  // every target and stop
  } catch (const std::exception& e) {
    // The travel check names the move by its index in the played schedule: with an approach,
    // the profile's move i is move i + 1.
    return ControlOutcome::failure(
        std::string(e.what()) +
        (approach ? " (move 0 is the approach to the profile's start)" : ""));
  }
  LoopRequest request(LoopCommand::kProfile);
  request.from = from;
  request.schedule = schedule.get();
  request.tag = take_tag();
  // Held before the request is queued: the loop may use it from the cycle that takes it.
  schedules_.push_back(HeldSchedule{request.tag, std::move(schedule)});
  const SetpointSchedule& held = *schedules_.back().schedule;
  if (auto why = submit(request)) {
    release_schedules();  // refused: answered and not in use, freed now
    return ControlOutcome::failure(*why);
  }
  spdlog::info("profile {}: {} ({} moves{}, {} s) from {} m", request.tag, path, moves.size(),
               approach ? " after an approach" : "", schema::approx(held.duration()),
               schema::approx(from));
  ControlOutcome out;
  out.data["request"] = request.tag;
  out.data["file"] = path;
  out.data["moves"] = moves.size();
  out.data["approach"] = approach;
  out.data["from"] = from;
  out.data["duration_s"] = held.duration();
  return out;
}

ControlOutcome DaemonMotion::stop_motion() {
  const std::lock_guard<std::mutex> lock(mutex_);
  LoopRequest request(LoopCommand::kHalt);
  if (auto why = submit(request)) return ControlOutcome::failure(*why);
  // The motion state of the cycle that answered (stored before the answer).
  const auto motion =
      static_cast<MotionState>(d_.stats->motion_state.load(std::memory_order_relaxed));
  spdlog::info("stop {}: {}", request.tag,
               motion == MotionState::kHalting ? "the motion decelerates to rest" : "at rest");
  ControlOutcome out;
  out.data["request"] = request.tag;
  out.data["motion"] = motion_state_name(motion);
  return out;
}

}  // namespace stagectl
