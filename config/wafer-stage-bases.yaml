# config/wafer-stage.yaml with the friction and ripple bases: the same 15 kg wafer stage and
# default feedforward (offline-calibrated mass only), learning velocity, acceleration and jerk
# and also Coulomb friction (tanh(v / v_b)) and the first order of the force-constant ripple
# (F_nom sin and cos of 2π r / P) from θ = 0 (docs/results.md, "wafer-stage-bases").
loop: {rate_hz: 10000}
trajectory: {velocity: 0.5, acceleration: 10.0, jerk: 1000.0, snap: 2.0e5}
feedback:
  # kp (1 + s/ωd + ωi/s), eq. (2): ~100 Hz bandwidth on 15 kg, ωd = ω_b/3, ωi = ω_b/10.
  pid: {kp: 1.87e6, wd_hz: 33.3, wi_hz: 10.0}
  lowpass: {frequency_hz: 400, damping: 0.7}
  force_limit: 1000
feedforward:
  mass: 14.85        # offline calibration, 1 % light
  damping: 0.0
  theta: {velocity: 0, acceleration: 0, jerk: 0, snap: 0}
  # The band of the Coulomb basis is the plant's smoothing width (coulomb_velocity, 1e-4 m/s
  # by default), the ripple period its magnet pitch (force_ripple.period).
  bases: {coulomb_band: 1.0e-4, ripple_period: 0.05}
learning:
  enabled: true
  parameters: [velocity, acceleration, jerk, coulomb, ripple_sin1, ripple_cos1]
  estimator: lowpass              # eq. (16) of the experimental paper, as implemented there
  horizon: 0.01
  adaptation_rate: 2.0
  instruments: {velocity: 50.0, acceleration: 22.3, jerk: 3.0e-3, coulomb: 1.0}
# A bus per direction (docs/bus.md, "Two buses"): the encoder frames on vcan0, the actuator
# frames on vcan1; at 10 kHz one bus would carry 96 % of each cycle, above the 70 % rule.
can: {interface: vcan0, tx_interface: vcan1}
encoder: {counts_per_meter: 1.0e10}
actuator: {newton_per_count: 1.0e-6}
# The lockstep tests play a profile with this config, so the drive is enabled at start; a
# service config leaves the default `enable: command` (disabled until the enable command).
start: {enable: on_start}
# The plant and profile the daemon plays with the embedded emulator when the command line names
# none; check-config also derives the default low-pass gain C from this profile.
run: {plant: plant/wafer-stage.yaml, profile: profiles/wafer-stage.yaml}
