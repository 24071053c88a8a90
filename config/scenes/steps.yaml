# (c) Aluminium sample with a step pattern: three steps 515.3, 503.5 and 454.7 µm below the
# top surface (the autofocus paper's topography test at ×3800, Table IV). Four bands across
# the field: top surface, step 1, step 2, step 3.
name: steps
description: aluminium sample with steps 515.3, 503.5 and 454.7 µm deep
reference: sample
default_tcp_pose: {xyz: [0.0, 0.0, 9.6e-3]}
objects:
  - name: sample
    shape: plane
    attach: sem
    pose: {xyz: [0.0, 0.0, 9.1e-3]}
    extent: [400.0e-6, 400.0e-6]
    material: aluminium
    texture: {period: 120.0e-6, amplitude: 0.35, seed: 31}
    pattern:
      type: steps
      resolution: 0.2e-6
      regions:
        - {rect: [-19.0e-6, -200.0e-6, 0.0, 200.0e-6], depth: 515.3e-6}
        - {rect: [0.0, -200.0e-6, 19.0e-6, 200.0e-6], depth: 503.5e-6}
        - {rect: [19.0e-6, -200.0e-6, 200.0e-6, 200.0e-6], depth: 454.7e-6}
  - name: holder
    shape: plane
    attach: sem
    pose: {xyz: [0.0, 0.0, 11.0e-3]}
    material: carbon
