# The simulated robot's 'true' kinematics: Table II of sem-robot-calibration-point-link (the
# calibrated model of the real robot). The table gives no TCP z: the nominal 50 mm is kept.
# Only the simulated robot moves with this model; every other node knows only the nominal or
# a calibrated one. Same schema and units as robot_nominal.yaml; its backlash is the simulated
# drives' true play.
joints:
- {name: j1, type: prismatic, beta: 0.0, alpha: 0.0, d: 0.0, theta: 0.0, r: 0.0}
- {name: j2, type: prismatic, beta: 0.0, alpha: -1.567574448995715, d: 0.0, theta: 1.565139714689183,
  r: 0.0}
- {name: j3, type: prismatic, beta: 0.0, alpha: -1.5921504301930471, d: 0.0, theta: 3.1402644580290255,
  r: 0.0}
- {name: j4, type: revolute, beta: -0.006908013179393556, alpha: 0.02990447140367084, d: -2.0000000000000002e-07,
  theta: -0.001340412865531645, r: -2.0000000000000002e-07}
- {name: j5, type: revolute, beta: 0.0, alpha: -1.5782192121036283, d: -4.96e-05, theta: -1.5645777186700407,
  r: 2.29e-05}
- {name: j6, type: revolute, beta: 0.0, alpha: -1.5683964990734043, d: -0.00014340000000000002, theta: -5.93411945678072e-05,
  r: -0.041600000000000005}
tool: [-0.00075364, -0.00629653, 0.05]
backlash: [2.0e-6, 2.0e-6, 2.0e-6, 0.0, 0.0, 0.0]
