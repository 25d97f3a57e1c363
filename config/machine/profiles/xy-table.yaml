# Coordinated moves of the XY table (config/machine/xy-table.yaml): straight lines in axis
# space, both axes starting and arriving in the same sample; an axis a move does not name holds.
start: {x: 0.0, y: 0.0}
moves:
  - {to: {x: 0.05, y: 0.03}, dwell: 0.03}
  - {to: {y: -0.02}, dwell: 0.03}
  - {to: {x: -0.04, y: 0.01}, dwell: 0.03}
  - {to: {x: 0.0, y: 0.0}, dwell: 0.03}
repeat: 15
