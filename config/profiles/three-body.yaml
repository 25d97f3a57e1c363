# 60 varying moves, 1 mm to 200 mm, both directions, random dwell (the README's three-body result).
random: {count: 60, min_distance: 0.001, max_distance: 0.2, min_dwell: 0.01, max_dwell: 0.05, seed: 1, limit: 0.15}
repeat: 1
