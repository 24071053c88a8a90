# (f) Calibration target held by the robot: a 9 × 9 grid of gold circles on silicon,
# pitch 6 µm (for the affine-camera calibration of calibrated IBVS). Its plane faces the beam
# at the robot's home orientation.
name: grid
description: 9 × 9 gold circles, pitch 6 µm, on silicon (calibration target)
reference: tcp
default_tcp_pose: {xyz: [0.0, 0.0, 9.6e-3], rpy: [0.0, -1.5707963267948966, 3.141592653589793]}
objects:
  - name: target
    shape: plane
    attach: tcp
    pose: {rpy: [0.0, -1.5707963267948966, 3.141592653589793]}
    extent: [70.0e-6, 70.0e-6]
    material: silicon
    texture: {period: 80.0e-6, amplitude: 0.12, seed: 61}
    pattern: {type: grid, kind: circles, diameter: 3.0e-6, pitch: 6.0e-6, rows: 9, cols: 9,
              height: 60.0e-9, material: gold, resolution: 25.0e-9}
  - name: stage_floor
    shape: plane
    attach: sem
    pose: {xyz: [0.0, 0.0, 12.6e-3]}
    material: steel
