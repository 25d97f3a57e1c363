#pragma once
// Process signals. The handlers only set lock-free atomic flags (async-signal-safe); the loops
// poll them. SIGTERM/SIGINT request a clean stop (the loop sends zero-force, enable = 0 frames,
// then stops); SIGUSR1 and SIGUSR2 are counted (the emulator injects its next fault at SIGUSR1
// and clears it at SIGUSR2; in the daemon they change nothing, where their default action would
// kill it with the stage enabled).
// SIGHUP is counted and changes nothing else: its default action would kill the daemon (a
// `systemctl reload`, a closed terminal), and with the stage enabled that is an uncontrolled
// stop. The supervisor logs each new count and ignores it until live retuning exists.
// Threads that must not be interrupted (the RT loop, the learning thread) are started with
// these signals blocked (SignalBlock), so delivery always lands on the supervising thread.

#include <atomic>
#include <csignal>
#include <cstdint>

namespace stagectl {

// Installs the SIGTERM, SIGINT, SIGUSR1, SIGUSR2 and SIGHUP handlers (from_non_rt, once at
// start-up).
void install_signal_handlers();

// The process-wide stop flag. stop_flag() may be handed to loops as their stop condition.
std::atomic<bool>& stop_flag() noexcept;
inline bool stop_requested() noexcept {
  return stop_flag().load(std::memory_order_relaxed);
}
inline void request_stop() noexcept {
  stop_flag().store(true, std::memory_order_relaxed);
}
// The signal that requested the stop (0: none, or a request_stop() from code).
int stop_signal() noexcept;
// SIGUSR1 and SIGUSR2 deliveries so far.
std::uint32_t usr1_count() noexcept;
std::uint32_t usr2_count() noexcept;
// SIGHUP deliveries so far (any thread; a lock-free atomic the handler increments).
std::uint32_t hup_count() noexcept;
// For tests: clears the stop flag and signal number.
void reset_stop_flag() noexcept;

// Blocks SIGTERM, SIGINT, SIGUSR1, SIGUSR2 and SIGHUP in the calling thread while alive (threads
// created in the meantime inherit the mask); restores the previous mask on destruction.
class SignalBlock {
 public:
  SignalBlock();
  ~SignalBlock();
  SignalBlock(const SignalBlock&) = delete;
  SignalBlock& operator=(const SignalBlock&) = delete;

 private:
  sigset_t previous_;
};

}  // namespace stagectl
