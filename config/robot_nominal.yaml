# Nominal kinematic model of the 3P3R micro-robot: Table I of sem-robot-calibration-point-link
# (theoretical model, initial parameters ξ0). Khalil–Kleinfinger per joint, in chain order:
# rot(y, beta) rot(x, alpha) trans(x, d) rot(z, theta) trans(z, r); theta of a revolute and r of a
# prismatic joint are offsets added to the joint value. Radians and metres.
# j1-j3: x, y, z stages; j4, j5: goniometer (ry, rz); j6: rotation stage (rx).
# The one description of the robot every node reads (the visual servo and the calibration: their
# model_file / nominal_model): the joint names, the chain, the TCP, the drives' play
# (backlash, the datasheet's; here the simulated robot's, config/robot_true.yaml) and how the
# SEM camera frame sits in the robot base (base_camera_rpy: roll, pitch, yaw, R = Rz Ry Rx;
# the image axes along base -z and y, the beam along base x).
joints:
- {name: j1, type: prismatic, beta: 0.0, alpha: 0.0, d: 0.0, theta: 0.0, r: 0.0}
- {name: j2, type: prismatic, beta: 0.0, alpha: -1.5707963267948966, d: 0.0, theta: 1.5707963267948966,
  r: 0.0}
- {name: j3, type: prismatic, beta: 0.0, alpha: -1.5707963267948966, d: 0.0, theta: 3.141592653589793,
  r: 0.0}
- {name: j4, type: revolute, beta: 0.0, alpha: 0.0, d: 0.0, theta: 0.0, r: 0.0}
- {name: j5, type: revolute, beta: 0.0, alpha: -1.5707963267948966, d: 0.0, theta: -1.5707963267948966,
  r: 0.0}
- {name: j6, type: revolute, beta: 0.0, alpha: -1.5707963267948966, d: 0.0, theta: 0.0, r: -0.041600000000000005}
tool: [0.0, -0.005, 0.05]
backlash: [2.0e-6, 2.0e-6, 2.0e-6, 0.0, 0.0, 0.0]
base_camera_rpy: [0.0, -1.5707963267948966, 0.0]
