# The plant of config/machine/xy-table.yaml: two independent three-body chains
# (config/plant/three-body.yaml), one per axis.
axes:
  x: &three_body
    masses: [1.0, 2.0, 1.0]
    springs: [4.0e7, 4.0e7]
    dampers: [20.0, 20.0]
    force_body: 0
    measured_body: 0
    quantization: 1.0e-10
    seed: 1
    travel: [-0.55, 0.55]
  y: *three_body
