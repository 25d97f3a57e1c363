# 252 large and small point-to-point moves across a 300 mm wafer (experimental paper, Fig. 3).
# Dwell ≥ 20 ms so that each settling window [5, 15] ms is complete.
random: {count: 252, min_distance: 0.001, max_distance: 0.3, min_dwell: 0.02, max_dwell: 0.04, seed: 7, limit: 0.15}
repeat: 1
