"""The calibration node's states, as its status message says them (ROS-free)."""

from __future__ import annotations

from sem_core.states import JobState

__all__ = ['CalibrationState']


class CalibrationState(JobState):
    IDLE = 'idle'
    ACQUIRING = 'acquiring'
    ACQUIRED = 'acquired'            # detail: how many configurations, from where
    SOLVING = 'solving'
    SOLVED = 'solved'
    VALIDATING = 'validating'
    VALIDATED = 'validated'          # detail: each model's largest open-loop error
    CANCELLED = 'cancelled'
    STOPPED = 'stopped'              # the node stopped during a job
    FAILED = 'failed'                # detail: the reason
