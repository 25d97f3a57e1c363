#pragma once
// The daemon's trace recording and the full-rate capture around a trigger.
// Thread contract: constructed at the end of Daemon's constructor (start-up: may throw, exit 2);
// begin() and tick() on the supervising thread (run()), end() after every thread stopped.
// begin() starts the writer thread ("stagectl-trace"), end() stops it. start(), stop() and
// trigger() come from any non-RT thread (the control socket's); a mutex serialises them with
// the writer. The loop reaches none of this: it records into the TraceTap (runtime/
// trace_tap.hpp), lock-free.
//
// Files: the trace is the CSV of `stagectl sim --trace` (t, r, y, e, u, u_ff, θ) plus k, the
// machine state and the latched fault's cause, one row per cycle whose k is a multiple of the
// decimation. A capture goes next to the running trace, or into state_dir without one, as
// trace-capture-<trigger>-<UTC time>-k<cycle>.csv with the same columns.

#include <atomic>
#include <chrono>
#include <cstdint>
#include <fstream>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "daemon_impl.hpp"
#include "stagectl/runtime/trace_tap.hpp"

namespace stagectl {

// The CSV header of a trace and of a capture: a θ column per listed basis (listed_bases).
std::string trace_csv_header(const BasisVector<bool>& listed);
// One row (with '\n'), numbers as `stagectl sim --trace` writes them (12 significant digits).
void append_trace_row(std::string& out, const TraceSample& sample, const BasisVector<bool>& listed);

class DaemonTrace {
 public:
  explicit DaemonTrace(Daemon::Impl& impl);
  ~DaemonTrace();
  DaemonTrace(const DaemonTrace&) = delete;
  DaemonTrace& operator=(const DaemonTrace&) = delete;

  void begin();                                          // before the loop starts
  void tick(std::chrono::steady_clock::time_point now);  // every supervisor poll
  void end(DaemonSummary& summary);                      // after the threads stopped

  ControlOutcome start(const std::string& path, int decimate);
  ControlOutcome stop();
  ControlOutcome trigger();
  // The `trace` object of `status`: the running trace (file, rows so far) and the trigger
  // captures written since start (how many, the newest's file). Any thread but the loop's.
  nlohmann::ordered_json status_json() const;

  TraceTap& tap() { return *tap_; }

 private:
  void writer_loop();
  // Under mutex_: the stream's samples into the file; other streams' are discarded.
  void drain_locked();
  // Under mutex_: a capture (ready, or whatever the loop left at its end) into its file.
  void write_capture_locked();
  // Under mutex_: where a capture goes (next to the running trace, else state_dir; empty: nowhere).
  std::string capture_directory_locked() const;

  Daemon::Impl& d_;
  std::unique_ptr<TraceTap> tap_;
  BasisVector<bool> listed_;  // the θ columns (listed_bases of the configuration at start)
  std::thread writer_;
  std::atomic<bool> writer_stop_{false};
  bool loop_ended_ = false;

  mutable std::mutex mutex_;
  // The running trace.
  bool active_ = false;
  std::string path_;
  std::ofstream file_;
  std::uint32_t epoch_ = 0;
  int decimate_ = 1;
  std::uint64_t rows_ = 0;
  std::uint64_t overflow_base_ = 0;
  std::int64_t first_k_ = -1;
  std::int64_t last_k_ = -1;
  std::string buffer_;
  std::vector<std::string> captures_;         // files written since the trace started
  std::uint64_t captures_written_ = 0;        // since start, in status
  std::string last_capture_;                  // the newest capture's file, in status
  std::vector<TraceSample> capture_scratch_;  // sized for a capture at construction
  std::string capture_text_;                  // the capture's CSV, sized likewise
};

}  // namespace stagectl
