# The README's main job: `stagectld --config config/demo.yaml` runs the daemon with its plant
# emulator as a thread on an in-process CAN bus (no CAN hardware or kernel support needed),
# plays a three-body profile with online learning and ends with a report (JSON when asked).
# clock: encoder makes the embedded emulator run in lockstep (encoder frame k → actuator frame
# k → plant step), and the learning thread's θ reaches the loop at fixed sample counts: two
# runs from the same θ give the same θ and errors bit for bit (a run resumes from state_dir's
# theta.json, so start from an empty state_dir to reproduce one). It runs as fast as the
# machine allows, or in real time with `stagectld --pace realtime`. On the stage controller
# PC, `clock: timer` with `priority: 80` runs at 10 kHz in real time against the drive.
loop: {rate_hz: 10000, clock: encoder, priority: 0, require_realtime: false}
trajectory: {velocity: 1.0, acceleration: 20.0, jerk: 2000.0, snap: 5.0e5}
feedback:
  pid: {kp: 5.9218e5, ki: 3.10e7, kd: 1.5708e3}
  lowpass: {frequency_hz: 250, damping: 0.5}
  notches:
    - {frequency_hz: 1000, zero_damping: 0.005, pole_damping: 0.1}
    - {frequency_hz: 1420, zero_damping: 0.005, pole_damping: 0.1}
  force_limit: 500
feedforward:
  mass: 4.08
  damping: 0.0
learning:
  enabled: true
  parameters: [acceleration, snap]
  estimator: window
  horizon: 0.01
  adaptation_rate: 2.0
  instruments: {acceleration: 6.12, snap: -4.217e-7}
# Two in-process buses, one per direction, as on a real stage (docs/bus.md, "Two buses"): the
# encoder frames on `virtual`, the actuator frames on `virtual1`. One bus at 10 kHz would carry
# 96 % of each cycle, above the 70 % design rule.
can: {interface: virtual, tx_interface: virtual1, fd: true, node_id: 1}
encoder: {counts_per_meter: 1.0e10}
actuator: {newton_per_count: 1.0e-6}
# Lockstep runs in the drive's time: the encoder timeout counts samples the drive sent and the
# loop never got (the default 3), so a host stall is not a fault. A drive that falls silent is
# peer_lost after peer_timeout_s of the loop's own running time (its stalls restart the count):
# 2 s, because on a shared desktop without real-time priority the emulator thread alone can be
# descheduled for a long time while the loop thread runs.
safety: {following_error_limit: 1.0e-3, peer_timeout_s: 2.0}
# The demo enables the drive itself at start, so that it plays its profile without an operator;
# a service config leaves the default `enable: command` (disabled until the enable command).
start: {enable: on_start}
# The control socket (docs/control.md): /tmp, because the default /run/stagectl is writable by
# root only (systemd's RuntimeDirectory makes it for the service). `stagectl status --config
# config/demo.yaml` finds it here.
control: {socket: /tmp/stagectl-demo.sock}
run:
  plant: plant/three-body.yaml
  profile: profiles/three-body.yaml
# The learned θ persists here between demo runs (a normal user may not write the default
# /var/lib/stagectl); the next run resumes from it (docs/state.md). Delete the folder to start over.
state_dir: /tmp/stagectl-demo
