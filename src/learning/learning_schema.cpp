#include "stagectl/learning/learning_schema.hpp"

#include <cmath>
#include <limits>

namespace stagectl {

HorizonCheck check_horizon(double horizon, double rate_hz) {
  HorizonCheck check;
  const double ts = 1.0 / rate_hz;
  if (!(horizon >= kMinHorizonSamples * ts)) {
    const schema::Range r =
        schema::closed(kMinHorizonSamples * ts, std::numeric_limits<double>::infinity());
    check.error = "must be " + r.describe() + " (two samples at " + schema::num(rate_hz) +
                  " Hz) (got " + schema::num(horizon) + ")";
    return check;
  }
  const double samples = std::round(horizon / ts);
  if (samples > kMaxHorizonSamples) {
    check.error = "must hold at most " + schema::num(kMaxHorizonSamples) + " samples at " +
                  schema::num(rate_hz) + " Hz (got " + schema::num(horizon) + " s, " +
                  schema::num(samples) + " samples)";
    return check;
  }
  if (horizon * rate_hz < kNoisyHorizonSamples) {
    check.warning = "holds only " + schema::num(horizon * rate_hz) +
                    " samples; the least-squares estimate will be noisy (" +
                    schema::num(kNoisyHorizonSamples) + " or more recommended)";
  }
  return check;
}

}  // namespace stagectl
