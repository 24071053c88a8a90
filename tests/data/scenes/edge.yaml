# Test scene: a straight gold/silicon boundary 20 nm high, slanted 5° from the image columns,
# through the image centre, no texture and no edge effect: its edge spread function gives the
# beam spot (slanted-edge method) for the depth-of-field measurement.
name: edge
description: slanted gold-on-silicon edge for spot-size measurements
reference: substrate
materials:
  gold: {edge_gain: 0.0}
  silicon: {edge_gain: 0.0}
objects:
  - name: film
    shape: box
    attach: sem
    size: [200.0e-6, 400.0e-6, 20.0e-9]
    pose: {xyz: [99.6195e-6, 8.7156e-6, 9.59999e-3], rpy: [0.0, 0.0, 0.0872665]}
    material: gold
    texture: {amplitude: 0.0}
  - name: substrate
    shape: plane
    attach: sem
    pose: {xyz: [0.0, 0.0, 9.6e-3]}
    material: silicon
    texture: {amplitude: 0.0}
