# The IBVS paper's optical microscope, simulated (sem_camera_node with instrument: optical):
# 640×480 px of 9.9 µm pitch at 33 frames/s, total magnification 1.59 (the paper's 1×; 6.39
# for 4×), weak perspective, shallow depth of field. Scene: a 400 µm textured cube held by
# the robot, the TCP at its centre, 50 mm below the objective's reference plane; the lens is
# focused on the cube's top face (200 µm above the TCP).
# Use: scripts/run_node.sh sem_camera_node --params-file config/optical/ibvs_camera.yaml
/**:
  ros__parameters:
    instrument: optical
    scene: microcube
    magnification: 1.59
    width: 640
    height: 480
    bits: 8
    pixel_pitch: 9.9e-6
    numerical_aperture: 0.035
    wavelength: 550.0e-9
    kappa1: 0.0
    gaussian_noise: 2.0
    frame_rate: 33.0
    brightness: 0.05
    contrast: 1.0
    working_distance: 49.8e-3
    wd_max: 0.1
    hysteresis: 0.0
    drift_rate: 0.0
    scan_jitter: 0.0
    frame_id: optical_image
    # The robot base 40.4 mm lower than under the SEM: the TCP at its home joints on the
    # optical axis, 50 mm from the reference plane.
    robot_base_pose: [-8.3753665999056e-3, -6.324634062253367e-3, 50.566971630474017e-3, 0.0, 1.5707963267948966, 0.0]
