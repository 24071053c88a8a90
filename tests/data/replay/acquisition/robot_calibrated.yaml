# Calibrated by point-link from /work/main/tests/data/replay.new/acquisition/point_link.csv
joints:
- {name: j1, type: prismatic, beta: 0.0, alpha: 0.0, d: 0.0, theta: 0.0, r: 0.0}
- {name: j2, type: prismatic, beta: 0.0, alpha: -1.569593308174993, d: 0.0, theta: 1.5652146128041065, r: 0.0}
- {name: j3, type: prismatic, beta: -0.004270588408555022, alpha: -1.591575600757914, d: 0.0, theta: 3.141592653589793, r: 0.0}
- {name: j4, type: revolute, beta: -0.006708052261559867, alpha: 0.02979858116636927, d: 0.0, theta: 0.0, r: 0.0}
- {name: j5, type: revolute, beta: 0.005708847426377282, alpha: -1.5781521805528216, d: -4.773840254678919e-05, theta: -1.5707963267948966, r: 3.8251692339517805e-05}
- {name: j6, type: revolute, beta: -0.11910628176613483, alpha: -1.5668684745634234, d: -0.00014163922883001818, theta: 0.0, r: -0.04159183029696092}
tool: [0.0, -0.006341855837595163, 0.05]
calibration:
  method: point-link
  configurations: 16
  rejected: []
  fixed_point: [0.0005670864055286527, 0.006339809457615533, 0.008373695080374867]
  spread_nominal_m: 0.0006474435258062848
  spread_calibrated_m: 1.0633101588852069e-06
  holdout_rms_m: 1.549541610467042e-06
  condition: 91.28874105919337
  parameters:
    j1.beta: {identifiable: false, sigma: null}
    j1.alpha: {identifiable: false, sigma: null}
    j1.d: {identifiable: false, sigma: null}
    j1.theta: {identifiable: false, sigma: null}
    j1.r: {identifiable: false, sigma: null}
    j2.beta: {identifiable: false, sigma: null}
    j2.alpha: {identifiable: true, sigma: 0.002070465056923221}
    j2.d: {identifiable: false, sigma: null}
    j2.theta: {identifiable: true, sigma: 0.0011813546129064458}
    j2.r: {identifiable: false, sigma: null}
    j3.beta: {identifiable: true, sigma: 0.002032967309375944}
    j3.alpha: {identifiable: true, sigma: 0.0005611202305186417}
    j3.d: {identifiable: false, sigma: null}
    j3.theta: {identifiable: false, sigma: null}
    j3.r: {identifiable: false, sigma: null}
    j4.beta: {identifiable: true, sigma: 0.0003860775422971704}
    j4.alpha: {identifiable: true, sigma: 0.00029180625831906306}
    j4.d: {identifiable: false, sigma: null}
    j4.theta: {identifiable: false, sigma: null}
    j4.r: {identifiable: false, sigma: null}
    j5.beta: {identifiable: true, sigma: 0.0003935382006786426}
    j5.alpha: {identifiable: true, sigma: 0.0003009061239977234}
    j5.d: {identifiable: true, sigma: 7.050481176516912e-06}
    j5.theta: {identifiable: false, sigma: null}
    j5.r: {identifiable: true, sigma: 1.2570982570788716e-06}
    j6.beta: {identifiable: true, sigma: 0.00010333157869602002}
    j6.alpha: {identifiable: true, sigma: 0.0020527355392051185}
    j6.d: {identifiable: true, sigma: 8.115739712448506e-07}
    j6.theta: {identifiable: false, sigma: null}
    j6.r: {identifiable: true, sigma: 1.3207615191804468e-05}
    tool.x: {identifiable: false, sigma: null}
    tool.y: {identifiable: true, sigma: 5.139198256702513e-07}
    tool.z: {identifiable: false, sigma: null}
