# Three-body chain of van Keulen, Oomen, Heemels, Fig. 3: force and measurement on body 0
# (collocated; docs/plant.md).
masses: [1.0, 2.0, 1.0]
springs: [4.0e7, 4.0e7]
dampers: [20.0, 20.0]
force_body: 0
measured_body: 0
viscous_friction: 0.0
coulomb_friction: 0.0
force_ripple: {amplitude: 0.0, period: 0.01}
mass_drift_per_s: 0.0
delay_samples: 0.0
noise_rms: 0.0
quantization: 1.0e-10
seed: 1
# Hard end stops of the force body: 5 cm beyond the ±0.5 m of limits.position (the profiles
# stay within ±0.15 m, so the stops are never reached in normal runs).
travel: [-0.55, 0.55]
