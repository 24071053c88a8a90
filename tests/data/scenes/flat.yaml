# Test scene: one untextured steel plane at 9.6 mm (signal-to-noise measurements).
name: flat
description: untextured flat steel plane
reference: plate
objects:
  - name: plate
    shape: plane
    attach: sem
    pose: {xyz: [0.0, 0.0, 9.6e-3]}
    material: steel
    texture: {amplitude: 0.0}
