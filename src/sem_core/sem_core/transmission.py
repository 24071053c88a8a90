"""Drive-to-stage transmission with backlash (ROS-free), shared by the simulated robot and the
calibration's estimate of where the stages really are.

An encoder on the drive measures the drive; the stage follows it through a play of
``backlash`` (a dead band): it moves only when the drive pushes it from one side of the play
or the other, so at rest it sits half the play behind the last direction of motion.
"""

from __future__ import annotations

import numpy as np

__all__ = ['follow_play']


def follow_play(stage: np.ndarray, drive: np.ndarray, backlash: np.ndarray) -> np.ndarray:
    """The stage position after the drive moved to ``drive`` (per axis, play ``backlash``)."""
    half = np.asarray(backlash, dtype=float) / 2
    return np.where(drive > stage + half, drive - half,
                    np.where(drive < stage - half, drive + half, stage))
