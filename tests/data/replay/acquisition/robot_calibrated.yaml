# Calibrated by point-link from /work/main/tests/data/replay.new/acquisition/point_link.csv
joints:
- {name: j1, type: prismatic, beta: 0.0, alpha: 0.0, d: 0.0, theta: 0.0, r: 0.0}
- {name: j2, type: prismatic, beta: 0.0, alpha: -1.5729253267204286, d: 0.0, theta: 1.5642086600136866, r: 0.0}
- {name: j3, type: prismatic, beta: 0.0, alpha: -1.5923663330532147, d: 0.0, theta: 3.141592653589793, r: 0.0}
- {name: j4, type: revolute, beta: -0.006863583609266924, alpha: 0.03015989885166757, d: 0.0, theta: -0.00739655442375411, r: 0.0}
- {name: j5, type: revolute, beta: 0.005294892883110038, alpha: -1.5784472671663237, d: -2.8188409785429966e-05, theta: -1.5707963267948966, r: 3.8218737453290436e-05}
- {name: j6, type: revolute, beta: -0.1192691476633049, alpha: -1.5635884268621687, d: -0.0001408056366264396, theta: 0.0, r: -0.04158977480407066}
tool: [0.0, -0.006341267060015786, 0.05]
calibration:
  method: point-link
  configurations: 16
  rejected: []
  fixed_point: [0.0005542025789102466, 0.006368925189050421, 0.008374106432576198]
  spread_nominal_m: 0.0006471331282159705
  spread_calibrated_m: 9.773460164434082e-07
  holdout_rms_m: 1.6181738800704386e-06
  condition: 91.2889379625973
  parameters:
    j1.beta: {identifiable: false, sigma: null}
    j1.alpha: {identifiable: false, sigma: null}
    j1.d: {identifiable: false, sigma: null}
    j1.theta: {identifiable: false, sigma: null}
    j1.r: {identifiable: false, sigma: null}
    j2.beta: {identifiable: false, sigma: null}
    j2.alpha: {identifiable: true, sigma: 0.007990287518801284}
    j2.d: {identifiable: false, sigma: null}
    j2.theta: {identifiable: true, sigma: 0.0017062504634430624}
    j2.r: {identifiable: false, sigma: null}
    j3.beta: {identifiable: false, sigma: null}
    j3.alpha: {identifiable: true, sigma: 0.00044155574938173196}
    j3.d: {identifiable: false, sigma: null}
    j3.theta: {identifiable: false, sigma: null}
    j3.r: {identifiable: false, sigma: null}
    j4.beta: {identifiable: true, sigma: 0.0019062206716156705}
    j4.alpha: {identifiable: true, sigma: 0.0015864542947511874}
    j4.d: {identifiable: false, sigma: null}
    j4.theta: {identifiable: true, sigma: 0.007307289820057933}
    j4.r: {identifiable: false, sigma: null}
    j5.beta: {identifiable: true, sigma: 0.001853325991122254}
    j5.alpha: {identifiable: true, sigma: 0.0016287313787066522}
    j5.d: {identifiable: true, sigma: 1.4587371553033421e-05}
    j5.theta: {identifiable: false, sigma: null}
    j5.r: {identifiable: true, sigma: 6.005280750369643e-06}
    j6.beta: {identifiable: true, sigma: 0.000529377508419399}
    j6.alpha: {identifiable: true, sigma: 0.007352915352446035}
    j6.d: {identifiable: true, sigma: 5.286005688961702e-06}
    j6.theta: {identifiable: false, sigma: null}
    j6.r: {identifiable: true, sigma: 4.2788137120529765e-05}
    tool.x: {identifiable: false, sigma: null}
    tool.y: {identifiable: true, sigma: 5.06872371639053e-07}
    tool.z: {identifiable: false, sigma: null}
