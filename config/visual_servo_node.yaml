# Parameters of visual_servo_node (SI units: m, s, rad; image positions in px). Loaded by
# scripts/run_node.sh. Paper values: Q = diag(0.9, 0.9), L = diag(0.025, 0.05) (IBVS paper);
# the stereo paper's per-frame λ = 0.05 is gain = 0.05 × 33 frames/s = 1.65 /s.
/**:
  ros__parameters:
    use_sim_time: false
    mode: center_homography
    gain: 2.0
    max_step: 0.5
    depth_gain: 1.0
    use_depth: true
    feed_forward: true
    depth_timeout: 1.0
    q_weights: [0.9, 0.9]
    l_weights: [0.025, 0.05]
    step_unit: 0.21212121212121213     # px per frame period: 7 px/s at 33 frames/s
    ibvs_joints: [0, 1]
    camera_file: runs/affine_camera.yaml
    initial_jacobian: [0.0]
    rls_forgetting: 0.95
    rls_p0: 1.0e12
    play_crossing: 1.5            # the play taken up in 1.5 s when a stage's motion reverses
    object_centre: [-1.0, -1.0]
    feature_radius: 100.0
    object_segmentation: true
    max_features: 100
    min_inliers: 12
    ransac_px: 1.5
    max_velocity: [0.5e-3, 0.5e-3, 0.5e-3, 0.0, 0.0, 0.0]
    converge_px: 1.0
    converge_frames: 5
    stale_periods: 2.0
    # the robot: chain, joint names, backlash, camera (1) axes in the base (base_camera_rpy)
    model_file: config/robot_nominal.yaml
    stereo_cameras: [cam1, cam2]
    stereo_file: runs/stereo_calibration.yaml
    calibration_pattern: circles
    calibration_grid: 7
    calibration_step: 1.0e-6
    calibration_approach: 5.0e-6
    calibration_settle: 0.2
    calibration_speed: 0.2e-3
    stereo_points: 30
    stereo_range: 150.0e-6
    stereo_starts: 20
    rate: 20.0
