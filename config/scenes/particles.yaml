# (b) Gold particles on silicon, their top surfaces 177 nm above the silicon (the depth the
# autofocus paper measures at ×25000, its Fig. 9). Scene argument `depth` [m]: the height
# of the silicon surface (default 9.6 mm).
name: particles
description: gold particles 177 nm high on a silicon substrate
reference: substrate
default_tcp_pose: {xyz: [0.0, 0.0, 9.6e-3]}
objects:
  - name: substrate
    shape: plane
    attach: sem
    pose: {xyz: [0.0, 0.0, '${depth:9.6e-3}']}
    extent: [600.0e-6, 600.0e-6]
    material: silicon
    texture: {period: 16.0e-6, amplitude: 0.25, seed: 21}
    pattern: {type: particles, count: 220, radius_min: 0.15e-6, radius_max: 0.6e-6,
              height: 177.0e-9, material: gold, seed: 7, resolution: 10.0e-9,
              tile: [40.0e-6, 40.0e-6]}
  - name: holder
    shape: plane
    attach: sem
    pose: {xyz: [0.0, 0.0, 9.7e-3]}
    material: carbon
