"""Visual servoing of the robot on SEM or optical images.

Homography centring, calibrated and uncalibrated IBVS, two-camera PBVS.
"""
