"""Point-link calibration of the robot from the SEM image and its encoders.

Then open-loop rotation about the object with the calibrated model.
"""
