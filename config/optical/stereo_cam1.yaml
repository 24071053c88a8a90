# The stereo paper's optical microscope 1 of 2, simulated (sem_camera_node, instrument
# optical): IDS uEye 2.2 µm pixels behind a 50 mm objective at total magnification 1; a
# 640×480 region of the 2560×1920 sensor (frame rate assumed 33 Hz; the paper gives none).
# Here camera 1 looks down the world z axis (onto the cube's top face).
# Use: scripts/run_node.sh sem_camera_node --params-file config/optical/stereo_cam1.yaml \
#        -r __ns:=/cam1
/**:
  ros__parameters:
    instrument: optical
    scene: microcube
    magnification: 1.0
    width: 640
    height: 480
    bits: 8
    pixel_pitch: 2.2e-6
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
    frame_id: cam1_image
    camera_pose: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    robot_base_pose: [-8.3753665999056e-3, -6.324634062253367e-3, 50.566971630474017e-3, 0.0, 1.5707963267948966, 0.0]
