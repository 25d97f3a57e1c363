# A second wafer-stage x-axis that only the wafer-stage learning test uses: heavier beam, lighter
# carrier on a softer mount (first mode ≈ 2.1 kHz), more Coulomb and less viscous friction, a
# 1.5 % force-constant ripple of a 32 mm pitch with a phase, and cogging-free like the first.
masses: [10.5, 3.5]
springs: [4.5e8]
dampers: [1500.0]
force_body: 0
measured_body: 0
viscous_friction: 20.0
coulomb_friction: 1.6
force_ripple: {amplitude: 0.015, period: 0.032, phase: 0.9}
delay_samples: 1.0
noise_rms: 1.0e-9
quantization: 1.0e-10
seed: 5
travel: [-0.55, 0.55]
