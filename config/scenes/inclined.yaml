# (e) A flat textured surface inclined about the image x axis (the autofocus paper's
# orientation test at ×5300, Tables V and VI). The angle comes from the scene argument
# `inclination` [rad] (default 27.13°); its depth grows along the image rows.
name: inclined
description: textured surface inclined by ${inclination:0.473508} rad about the image x axis
reference: surface
default_tcp_pose: {xyz: [0.0, 0.0, 9.6e-3]}
objects:
  - name: surface
    shape: plane
    attach: sem
    pose: {xyz: [0.0, 0.0, 9.6e-3], rpy: ['${inclination:0.473508}', 0.0, 0.0]}
    extent: [300.0e-6, 300.0e-6]
    material: steel
    texture: {period: 80.0e-6, amplitude: 0.45, seed: 51}
  - name: holder
    shape: plane
    attach: sem
    pose: {xyz: [0.0, 0.0, 10.5e-3]}
    material: carbon
