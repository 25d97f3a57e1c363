#pragma once
// Servo-error metrics over a profile: RMS and peak of the true error during moves for the first
// and last ten moves, and the settling-window metrics of van Keulen, Kleefstra, Beerens,
// eqs. (24)-(25): the peak-to-peak error and the moving average in [5, 15] ms after each move.

#include <cstdint>
#include <vector>

namespace stagectl {

struct ErrorStats {
  double rms = 0.0;
  double peak = 0.0;
  std::uint64_t samples = 0;
};

struct MoveRecord {
  int index = 0;
  double start_time = 0.0;
  double end_time = 0.0;
  double distance = 0.0;
  ErrorStats during;             // samples inside the move
  double settle_p2p = 0.0;       // eq. (24) over [end + 5 ms, end + 15 ms]
  double settle_ma = 0.0;        // eq. (25) at t = 5 ms with T = 10 ms
  bool settle_complete = false;  // the whole window was observed before the next move
};

struct MetricsSummary {
  ErrorStats first10;
  ErrorStats last10;
  ErrorStats all_moves;
  double settle_p2p_last100 = 0.0;    // median over the last (up to) 100 complete windows
  double settle_ma5ms_last100 = 0.0;  // median of |MA| over the same moves
  int settle_windows = 0;
  int moves = 0;
};

// Streaming collector. Feed every sample in time order. Not real-time code (it allocates
// one record per move).
class MetricsCollector {
 public:
  struct Window {
    double begin_after_end = 0.005;  // [s] after the move ends
    double end_after_end = 0.015;
  };
  MetricsCollector() = default;
  explicit MetricsCollector(Window window) : window_(window) {}

  // move_index: the schedule's move index at t (−1 before the first); moving: inside it.
  void add(double t, int move_index, bool moving, double move_start, double move_end,
           double move_distance, double error);
  MetricsSummary summary() const;
  const std::vector<MoveRecord>& moves() const { return moves_; }

 private:
  struct Accumulator {
    double sum_sq = 0.0;
    double peak = 0.0;
    std::uint64_t n = 0;
    double settle_min = 0.0, settle_max = 0.0, settle_sum = 0.0;
    std::uint64_t settle_n = 0;
  };
  void close_current();
  Window window_{};
  std::vector<MoveRecord> moves_;
  int current_ = -1;
  Accumulator acc_{};
  double last_t_ = 0.0;
};

ErrorStats combine(const std::vector<MoveRecord>& moves, std::size_t begin, std::size_t end);
double median(std::vector<double> values);

}  // namespace stagectl
