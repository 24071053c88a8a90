# The point-link calibration experiment (scripts/experiment.sh calibration): what it changes
# from config/sem_camera_node.yaml for sem_camera_node, loaded after it. SI units (m, s, rad).
# Only a /** block: a caller's -p name:=value still wins (see scripts/run_node.sh).
/**:
  ros__parameters:
    use_sim_time: true
    scene: sphere
    magnification: 4000.0         # 0.28 µm pixels, 72 µm field: the paper's 60 µm field
    width: 256
    height: 256
    dwell_time: 7.5e-6            # 0.5 s frames (the paper: 1 Hz)
