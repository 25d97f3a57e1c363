# An XY table of two uncoupled axes, each the learning paper's three-body case study
# (config/three-body.yaml, van Keulen, Oomen, Heemels, section 4): the same drive, controller
# and learning settings per axis, the identity map (docs/machine.md).
loop: {rate_hz: 10000}
start: {enable: on_start}
drives:
  - name: x
    node_id: 1
    can: {interface: vcan0, tx_interface: vcan1}
    encoder: {counts_per_meter: 1.0e10}
    actuator: {newton_per_count: 1.0e-6}
  - name: y
    node_id: 2
    can: {interface: vcan2, tx_interface: vcan3}
    encoder: {counts_per_meter: 1.0e10}
    actuator: {newton_per_count: 1.0e-6}
axes:
  - name: x
    trajectory: {velocity: 1.0, acceleration: 20.0, jerk: 2000.0, snap: 5.0e5}
    feedback: &three_body_feedback
      pid: {kp: 5.9218e5, ki: 3.10e7, kd: 1.5708e3}
      lowpass: {frequency_hz: 250, damping: 0.5}
      notches:
        - {frequency_hz: 1000, zero_damping: 0.005, pole_damping: 0.1}
        - {frequency_hz: 1420, zero_damping: 0.005, pole_damping: 0.1}
      force_limit: 500
    feedforward: &three_body_feedforward
      mass: 4.08          # m̂ = 1.02 · 4 kg
      damping: 0.0
      theta: {velocity: 0, acceleration: 0, jerk: 0, snap: 0}
    learning: &three_body_learning
      enabled: true
      parameters: [acceleration, snap]
      estimator: window
      horizon: 0.01
      adaptation_rate: 2.0
      instruments: {acceleration: 6.12, snap: -4.217e-7}
  - name: y
    trajectory: {velocity: 1.0, acceleration: 20.0, jerk: 2000.0, snap: 5.0e5}
    feedback: *three_body_feedback
    feedforward: *three_body_feedforward
    learning: *three_body_learning
