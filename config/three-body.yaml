# The learning paper's case study (van Keulen, Oomen, Heemels, section 4): a 1-2-1 kg
# three-body chain, PID + 250 Hz low-pass + notches at 1000 and 1420 Hz, Ts = 1e-4 s,
# m̂ = 1.02 (m1 + m2 + m3). Learns acceleration and snap from θ = 0.
loop: {rate_hz: 10000}
# Set-point bounds of a wafer-stage move; the snap content stays well below the 1 kHz mode.
trajectory: {velocity: 1.0, acceleration: 20.0, jerk: 2000.0, snap: 5.0e5}
feedback:
  pid: {kp: 5.9218e5, ki: 3.10e7, kd: 1.5708e3}
  lowpass: {frequency_hz: 250, damping: 0.5}
  notches:
    # Zero damping 0.005 and pole damping 0.1: the only reading of the paper's text that gives
    # a notch (depth 0.05) and a stable loop (docs/feedback.md).
    - {frequency_hz: 1000, zero_damping: 0.005, pole_damping: 0.1}
    - {frequency_hz: 1420, zero_damping: 0.005, pole_damping: 0.1}
  force_limit: 500
feedforward:
  mass: 4.08          # m̂ = 1.02 · 4 kg
  damping: 0.0        # ζ̂
  theta: {velocity: 0, acceleration: 0, jerk: 0, snap: 0}
learning:
  enabled: true
  parameters: [acceleration, snap]
  estimator: window
  horizon: 0.01                 # T [s]: the control bandwidth's time scale (paper: 0.01 s)
  adaptation_rate: 2.0          # ω_F [rad/s], 1/50 of ω_T = 100 rad/s
  instruments: {acceleration: 6.12, snap: -4.217e-7}   # θ^IV = 1.5 m̂ and −m̂²/ω_nt1²
# A bus per direction (docs/bus.md, "Two buses"): the encoder frames on vcan0, the actuator
# frames on vcan1; at 10 kHz one bus would carry 96 % of each cycle, above the 70 % rule.
can: {interface: vcan0, tx_interface: vcan1}
encoder: {counts_per_meter: 1.0e10}
actuator: {newton_per_count: 1.0e-6}
# The lockstep tests play a profile with this config, so the drive is enabled at start; a
# service config leaves the default `enable: command` (disabled until the enable command).
start: {enable: on_start}
