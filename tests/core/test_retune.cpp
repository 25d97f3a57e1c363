// Bumpless retuning of the feedback controller (docs/feedback.md, "Bumpless retuning"): the
// direct-form history the states are carried by, and the force step at a gain change on the
// three-body plant in closed loop. Values from config/three-body.yaml and config/plant/
// three-body.yaml: kp = 5.9218e5, ki = 3.10e7, kd = 1.5708e3, low-pass 250 Hz / β 0.5,
// notches 1000 and 1420 Hz (ζ_z 0.005, ζ_p 0.1), force limit 500 N, Ts = 1e-4 s; masses 1, 2,
// 1 kg, k = 4e7 N/m, d = 20 N s/m.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <vector>

#include "stagectl/control/feedback.hpp"
#include "stagectl/control/filters.hpp"
#include "stagectl/control/servo.hpp"
#include "stagectl/plant/chain_plant.hpp"

namespace stagectl {
namespace {

constexpr double kTs = 1e-4;

FeedbackParams three_body_feedback(double gain_scale = 1.0) {
  FeedbackParams f;
  f.pid.kp = 5.9218e5 * gain_scale;
  f.pid.ki = 3.10e7 * gain_scale;
  f.pid.kd = 1.5708e3 * gain_scale;
  f.lowpass = {250.0, 0.5};
  f.notches = {{1000.0, 0.005, 0.1}, {1420.0, 0.005, 0.1}};
  f.force_limit = 500.0;
  return f;
}

PlantParams three_body_plant() {
  PlantParams p;
  p.masses = {1.0, 2.0, 1.0};
  p.springs = {4.0e7, 4.0e7};
  p.dampers = {20.0, 20.0};
  return p;
}

// A 0.1 mm, 20 Hz sinusoidal reference without feedforward: the feedback carries the whole
// force (~6 N) and the error moves every sample, so a switch meets live states.
double reference(std::int64_t k) {
  return 1e-4 * std::sin(2.0 * std::numbers::pi * 20.0 * static_cast<double>(k) * kTs);
}

struct Switch {
  double jump = 0.0;        // |u_new,k − u_old,k|: the switch against the same cycle without it
  double bound = 0.0;       // |D_new − D_old| |e_k − e_{k−1}|
  double step = 0.0;        // |u_k − u_{k−1}| at the switch
  double prior_step = 0.0;  // the largest |u_j − u_{j−1}| of the period (500 cycles) before it
  double max_error_before = 0.0;  // the largest |e| of that period
  double max_error_after = 0.0;   // and of the cycles after the switch
};

// Closed loop for `before` cycles on `from` (3125: a crest of the reference, where the force
// is largest), then `to` takes over (or a fresh `to` when
// `take_over` is false) and runs `after` cycles.
Switch run_switch(const FeedbackParams& from, const FeedbackParams& to,
                  FeedbackController::Handover handover, bool take_over = true, int before = 3125,
                  int after = 3000) {
  ChainPlant plant(three_body_plant(), kTs);
  FeedbackController controller(from, kTs);
  Switch out;
  double last_u = 0.0;
  double last_e = 0.0;
  std::int64_t k = 0;
  for (; k < before; ++k) {
    const double e = reference(k) - plant.measured_position();
    const double u = controller.rt_step(e, 0.0).force;
    if (k >= before - 500) {
      out.prior_step = std::max(out.prior_step, std::abs(u - last_u));
      out.max_error_before = std::max(out.max_error_before, std::abs(e));
    }
    last_u = u;
    last_e = e;
    plant.step(u);
  }
  FeedbackController unswitched = controller;  // what cycle k would have been without it
  FeedbackController next(to, kTs);
  if (take_over) next.rt_take_over(controller, handover);
  const double e = reference(k) - plant.measured_position();
  const double u_old = unswitched.rt_step(e, 0.0).force;
  out.bound = std::abs(next.direct_gain() - controller.direct_gain()) * std::abs(e - last_e);
  const double u = next.rt_step(e, 0.0).force;
  out.jump = std::abs(u - u_old);
  out.step = std::abs(u - last_u);
  plant.step(u);
  for (++k; k < before + after; ++k) {
    const double ek = reference(k) - plant.measured_position();
    out.max_error_after = std::max(out.max_error_after, std::abs(ek));
    plant.step(next.rt_step(ek, 0.0).force);
  }
  return out;
}

// The transposed form's state is a linear map of the direct form's history, which does not
// depend on the numerator: two sections with the same poles driven by the same input hold the
// same history, and the map round-trips.
TEST(Retune, BiquadHistoryDependsOnThePolesAndTheInputOnly) {
  const ContinuousSection lp{{4.0e6, 0.0, 0.0}, {4.0e6, 2.0e3, 1.0}};
  Biquad a = tustin(lp, kTs, 300.0);
  Biquad b = a;
  b.b0 *= 1.7;
  b.b1 = -0.3 * a.b1;
  b.b2 = 2.5 * a.b2 + 0.01;
  for (int n = 0; n < 200; ++n) {
    const double x = std::sin(0.07 * n) + 0.3 * std::cos(0.31 * n);
    a.rt_step(x);
    b.rt_step(x);
  }
  double wa1 = 0, wa2 = 0, wb1 = 0, wb2 = 0;
  ASSERT_TRUE(a.rt_history(wa1, wa2));
  ASSERT_TRUE(b.rt_history(wb1, wb2));
  EXPECT_NEAR(wa1, wb1, 1e-9 * std::abs(wa1));
  EXPECT_NEAR(wa2, wb2, 1e-9 * std::abs(wa2));
  Biquad c = a;
  c.rt_set_history(wa1, wa2);
  EXPECT_NEAR(c.s1, a.s1, 1e-12 * (std::abs(a.s1) + 1.0));
  EXPECT_NEAR(c.s2, a.s2, 1e-12 * (std::abs(a.s2) + 1.0));
  // At rest: a constant input gives the DC gain times it, from the first sample on.
  Biquad r = a;
  ASSERT_TRUE(r.rt_set_rest(0.25));
  const double dc = (a.b0 + a.b1 + a.b2) / (1.0 + a.a1 + a.a2);
  EXPECT_NEAR(r.rt_step(0.25), 0.25 * dc, 1e-12);
  EXPECT_NEAR(r.rt_step(0.25), 0.25 * dc, 1e-12);
}

// A section whose numerator cancels a pole cannot give its history: refused, not invented.
TEST(Retune, BiquadHistoryRefusesAPoleZeroCancellation) {
  Biquad q;
  q.a1 = -0.5;
  q.a2 = 0.0;
  q.b0 = 1.0;
  q.b1 = -0.5;
  q.b2 = 0.0;  // (1 − 0.5 z⁻¹) / (1 − 0.5 z⁻¹)
  q.s1 = 0.1;
  double w1 = 1, w2 = 1;
  EXPECT_FALSE(q.rt_history(w1, w2));
  EXPECT_EQ(w1, 0.0);
}

// Taking over from a controller with the same parameters changes nothing: the next outputs are
// the running controller's.
TEST(Retune, SameParametersContinueTheSameController) {
  FeedbackController a(three_body_feedback(), kTs);
  for (int k = 0; k < 500; ++k) a.rt_step(1e-5 * std::sin(0.05 * k), 0.0);
  FeedbackController b(three_body_feedback(), kTs);
  b.rt_take_over(a);
  for (int k = 500; k < 600; ++k) {
    const double e = 1e-5 * std::sin(0.05 * k);
    const double ua = a.rt_step(e, 0.0).force;
    const double ub = b.rt_step(e, 0.0).force;
    ASSERT_NEAR(ub, ua, 1e-9 * std::abs(ua) + 1e-12) << "cycle " << k;
  }
}

// The gains scaled by 1.25 mid-motion: the force at the switch differs from the unswitched
// cycle by (D_new − D_old)(e_k − e_{k−1}) at most (the derivation, docs/feedback.md). Without
// the integrator's re-initialisation the filter states alone leave a step tens of times larger,
// and a fresh controller (states zero) a step of the whole force.
TEST(Retune, GainChangeInClosedLoopIsBumpless) {
  const FeedbackParams from = three_body_feedback();
  const FeedbackParams to = three_body_feedback(1.25);
  const Switch bumpless = run_switch(from, to, FeedbackController::Handover::kBumpless);
  const Switch carried = run_switch(from, to, FeedbackController::Handover::kCarryStates);
  const Switch fresh = run_switch(from, to, FeedbackController::Handover::kBumpless, false);
  std::printf(
      "gain ×1.25: jump %.3g N (bound %.3g N), carried states %.3g N, fresh %.3g N; "
      "step %.3g N, steps before ≤ %.3g N\n",
      bumpless.jump, bumpless.bound, carried.jump, fresh.jump, bumpless.step, bumpless.prior_step);
  EXPECT_GT(bumpless.bound, 0.0);
  EXPECT_LE(bumpless.jump, bumpless.bound * (1.0 + 1e-6) + 1e-9);
  EXPECT_GT(carried.jump, 10.0 * bumpless.bound);
  EXPECT_GT(fresh.jump, carried.jump);
  // So the switch is no larger a step than the motion makes anyway.
  EXPECT_LE(bumpless.step, 1.1 * bumpless.prior_step + bumpless.bound);
  // And the retuned loop keeps following: the error stays at the level before (with higher
  // gains, below it).
  EXPECT_LT(bumpless.max_error_after, bumpless.max_error_before);
}

// A different low-pass corner (new poles) and a third notch (a new section): the step at the
// switch obeys the same bound, the integrator absorbing what the carried states cannot match.
TEST(Retune, FilterChangesInClosedLoopAreBumpless) {
  const FeedbackParams from = three_body_feedback();
  FeedbackParams to = three_body_feedback();
  to.lowpass.frequency_hz = 300.0;
  to.notches.push_back({2000.0, 0.01, 0.1});
  const Switch bumpless = run_switch(from, to, FeedbackController::Handover::kBumpless);
  const Switch carried = run_switch(from, to, FeedbackController::Handover::kCarryStates);
  std::printf("low-pass 300 Hz + notch: jump %.3g N (bound %.3g N), carried states %.3g N\n",
              bumpless.jump, bumpless.bound, carried.jump);
  EXPECT_LE(bumpless.jump, bumpless.bound * (1.0 + 1e-6) + 1e-9);
  EXPECT_GT(carried.jump, 10.0 * (bumpless.bound + 1e-6));
  EXPECT_LT(bumpless.max_error_after, 1.5 * bumpless.max_error_before);
}

// Through the servo controller, as the loop does it: the swap hands the old controller back.
TEST(Retune, ServoControllerSwapsAndHandsTheOldOneBack) {
  const SetpointSchedule schedule;
  ServoController servo(three_body_feedback(), FeedforwardParams{4.08, 0.0, {}, 0.5}, schedule,
                        kTs);
  FeedbackController next(three_body_feedback(1.25), kTs);
  servo.rt_retune(next);
  EXPECT_DOUBLE_EQ(servo.feedback().params().pid.kp, 1.25 * 5.9218e5);
  EXPECT_DOUBLE_EQ(next.params().pid.kp, 5.9218e5);
}

}  // namespace
}  // namespace stagectl
