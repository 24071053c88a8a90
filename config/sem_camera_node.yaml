# Parameters of sem_camera_node (SI units: m, s, A, rad). Loaded by scripts/run_node.sh.
# The defaults are the autofocus paper's instrument: aperture 100 µm, WD 9.6 mm, 512×512
# frames at 180 ns, 100 pA.
/**:
  ros__parameters:
    use_sim_time: false
    backend: sim
    scene: sphere
    magnification: 8300.0
    dwell_time: 1.8e-7
    width: 512
    height: 512
    bits: 8
    beam_current: 1.0e-10
    aperture: 1.0e-4
    working_distance: 9.6e-3
    wd_min: 3.0e-3
    wd_max: 5.0e-2
    hysteresis: 5.0e-6
    drift_rate: 1.0e-9
    stage_drift: 2.0e-9           # the stage (sample and robot) in the image plane, r.m.s.
    scan_jitter: 5.0e-9
    astigmatism: [0.0, 0.0]       # the column's own [m of focal difference], hidden: a
    astigmatism_drift: 0.0        # stigmated column by default (e.g. [3.0e-6, -2.0e-6] and
    stigmator_limit: 5.0e-5       # 1.0e-9 m/s to develop stigmation; see docs/simulator.md)
    preview_rate: 10.0            # /sem/preview for the viewers, frames/s at most (0: none)
    preview_max_side: 512         # binned down by a whole factor to this longer side [px]
    preview_delay: 0.02           # [s] after its frame, when the loops are done with it
    # The robot base in the SEM frame (x, y, z, roll, pitch, yaw): the robot hangs beside the
    # column with its rotation stage (j6) horizontal, along the image x axis, and the true
    # TCP at its home joints on the optical axis at 9.6 mm (config/robot_true.yaml).
    robot_base_pose: [-8.3753665999056e-3, -6.324634062253367e-3, 10.166971630474017e-3, 0.0, 1.5707963267948966, 0.0]
