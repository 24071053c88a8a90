# Test scene: one finely textured flat plane at 9.6 mm (spot-size measurement from the image
# spectrum: defocused over focused power spectrum = exp(-4π²σ²k²)).
name: texture
description: finely textured flat plane
reference: plate
materials:
  steel: {edge_gain: 0.0}
objects:
  - name: plate
    shape: plane
    attach: sem
    pose: {xyz: [0.0, 0.0, 9.6e-3]}
    material: steel
    texture: {period: 40.0e-6, amplitude: 0.6, seed: 9}
