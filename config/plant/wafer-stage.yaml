# Wafer stage x-axis: beam (12 kg) with a carrier (3 kg) on a stiff, lightly damped mount
# (first mode ≈ 2.5 kHz), viscous and Coulomb friction, a position-dependent force constant,
# one sample of actuator delay, 1 nm measurement noise, 0.1 nm encoder.
masses: [12.0, 3.0]
springs: [5.92e8]
dampers: [2000.0]
force_body: 0
measured_body: 0
viscous_friction: 30.0
coulomb_friction: 1.0
force_ripple: {amplitude: 0.01, period: 0.05}
mass_drift_per_s: 0.0
delay_samples: 1.0
noise_rms: 1.0e-9
quantization: 1.0e-10
seed: 2
# Hard end stops of the force body: 5 cm beyond the ±0.5 m of limits.position (the profiles
# stay within ±0.15 m, so the stops are never reached in normal runs).
travel: [-0.55, 0.55]
