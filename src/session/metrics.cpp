#include "stagectl/session/metrics.hpp"

#include <algorithm>
#include <cmath>

namespace stagectl {

void MetricsCollector::add(double t, int move_index, bool moving, double move_start,
                           double move_end, double move_distance, double error) {
  if (move_index < 0) return;
  if (move_index != current_) {
    close_current();
    current_ = move_index;
    acc_ = Accumulator{};
    MoveRecord record;
    record.index = move_index;
    record.start_time = move_start;
    record.end_time = move_end;
    record.distance = move_distance;
    moves_.push_back(record);
  }
  if (moving) {
    acc_.sum_sq += error * error;
    acc_.peak = std::max(acc_.peak, std::abs(error));
    ++acc_.n;
  } else {
    // The settling window [end + 5 ms, end + 15 ms] of van Keulen, Kleefstra, Beerens.
    // A half-sample tolerance keeps the window's sample count independent of rounding.
    const double since_end = t - move_end;
    const double tolerance = 1e-9;
    if (since_end >= window_.begin_after_end - tolerance &&
        since_end < window_.end_after_end - tolerance) {
      if (acc_.settle_n == 0) {
        acc_.settle_min = acc_.settle_max = error;
      } else {
        acc_.settle_min = std::min(acc_.settle_min, error);
        acc_.settle_max = std::max(acc_.settle_max, error);
      }
      acc_.settle_sum += error;
      ++acc_.settle_n;
    }
    if (since_end >= window_.end_after_end - tolerance) {
      moves_.back().settle_complete = acc_.settle_n > 0;
    }
  }
  last_t_ = t;
}

void MetricsCollector::close_current() {
  if (current_ < 0 || moves_.empty()) return;
  MoveRecord& record = moves_.back();
  record.during.samples = acc_.n;
  record.during.rms = acc_.n ? std::sqrt(acc_.sum_sq / static_cast<double>(acc_.n)) : 0.0;
  record.during.peak = acc_.peak;
  if (acc_.settle_n > 0) {
    record.settle_p2p = std::abs(acc_.settle_max - acc_.settle_min);          // eq. (24)
    record.settle_ma = acc_.settle_sum / static_cast<double>(acc_.settle_n);  // eq. (25)
  }
}

ErrorStats combine(const std::vector<MoveRecord>& moves, std::size_t begin, std::size_t end) {
  ErrorStats stats;
  double sum_sq = 0.0;
  for (std::size_t i = begin; i < end && i < moves.size(); ++i) {
    const auto& m = moves[i].during;
    sum_sq += m.rms * m.rms * static_cast<double>(m.samples);
    stats.samples += m.samples;
    stats.peak = std::max(stats.peak, m.peak);
  }
  stats.rms = stats.samples ? std::sqrt(sum_sq / static_cast<double>(stats.samples)) : 0.0;
  return stats;
}

double median(std::vector<double> values) {
  if (values.empty()) return 0.0;
  std::sort(values.begin(), values.end());
  const std::size_t n = values.size();
  return n % 2 ? values[n / 2] : 0.5 * (values[n / 2 - 1] + values[n / 2]);
}

MetricsSummary MetricsCollector::summary() const {
  // close_current() mutates; summarise a copy so summary() can be called mid-run.
  MetricsCollector copy = *this;
  copy.close_current();
  const auto& moves = copy.moves_;
  MetricsSummary s;
  s.moves = static_cast<int>(moves.size());
  s.first10 = combine(moves, 0, std::min<std::size_t>(10, moves.size()));
  s.last10 = combine(moves, moves.size() > 10 ? moves.size() - 10 : 0, moves.size());
  s.all_moves = combine(moves, 0, moves.size());
  std::vector<double> p2p, ma;
  for (auto it = moves.rbegin(); it != moves.rend() && p2p.size() < 100; ++it) {
    if (!it->settle_complete) continue;
    p2p.push_back(it->settle_p2p);
    ma.push_back(std::abs(it->settle_ma));
  }
  s.settle_windows = static_cast<int>(p2p.size());
  s.settle_p2p_last100 = median(p2p);
  s.settle_ma5ms_last100 = median(ma);
  return s;
}

}  // namespace stagectl
