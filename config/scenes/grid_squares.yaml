# (f) Calibration target held by the robot: a 9 × 9 grid of gold squares on silicon,
# pitch 6 µm (for the affine-camera calibration of calibrated IBVS). Its plane faces the beam
# at the robot's home orientation. Arguments scale it for an optical microscope, e.g.
# scene_args "pitch=300e-6;size=200e-6;extent=3e-3;resolution=5e-6;z=0.05;floor=0.055".
name: grid_squares
description: 9 × 9 gold squares, pitch 6 µm, on silicon (calibration target)
reference: tcp
default_tcp_pose: {xyz: [0.0, 0.0, ${z:9.6e-3}], rpy: [0.0, -1.5707963267948966, 3.141592653589793]}
objects:
  - name: target
    shape: plane
    attach: tcp
    pose: {rpy: [0.0, -1.5707963267948966, 3.141592653589793]}
    extent: [${extent:70.0e-6}, ${extent:70.0e-6}]
    material: silicon
    texture: {period: ${texture:80.0e-6}, amplitude: 0.12, seed: 61}
    pattern: {type: grid, kind: squares, size: ${size:4.0e-6}, pitch: ${pitch:6.0e-6}, rows: 9, cols: 9,
              height: 60.0e-9, material: gold, resolution: ${resolution:25.0e-9}}
  - name: stage_floor
    shape: plane
    attach: sem
    pose: {xyz: [0.0, 0.0, ${floor:12.6e-3}]}
    material: steel
