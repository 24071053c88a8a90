# (a) A 10 µm gold sphere on a gold micro-beam, held by the robot: the object of the
# point-link calibration (sem-robot-calibration-point-link, Fig. 4). The sphere's centre is the
# TCP. TCP frame at the robot's home: x → beam direction (+z SEM), y → −y SEM, z → +x SEM;
# the micro-beam runs from the sphere back toward the robot (−z of the TCP frame).
name: sphere
description: 10 µm gold sphere on a gold micro-beam, held by the robot
reference: tcp
default_tcp_pose: {xyz: [0.0, 0.0, 9.6e-3], rpy: [0.0, -1.5707963267948966, 3.141592653589793]}
objects:
  - name: sphere
    shape: sphere
    attach: tcp
    radius: 5.0e-6
    material: gold
    texture: {period: 20.0e-6, amplitude: 0.6, seed: 3}
  - name: micro_beam
    shape: box
    attach: tcp
    size: [6.0e-6, 12.0e-6, 300.0e-6]
    pose: {xyz: [7.0e-6, 0.0, -152.0e-6]}
    material: gold
    texture: {period: 60.0e-6, amplitude: 0.3, seed: 4}
  - name: stage_floor
    shape: plane
    attach: sem
    pose: {xyz: [0.0, 0.0, 12.6e-3]}
    material: steel
    texture: {period: 400.0e-6, amplitude: 0.5, seed: 5}
