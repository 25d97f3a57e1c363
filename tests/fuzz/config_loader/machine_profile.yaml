# A machine profile of axes x and y (docs/configuration.md, "Machine profile file").
start: {x: 0.0, y: 0.01}
moves:
  - {to: {x: 0.1, y: 0.05}, dwell: 0.05}
  - {to: {y: 0.0}, dwell: 0.04, bounds: {y: {velocity: 0.5, acceleration: 10, jerk: 1000, snap: 1.0e5}}}
  - {to: {x: 0.0}}
repeat: 2
initial_dwell: 0.1
