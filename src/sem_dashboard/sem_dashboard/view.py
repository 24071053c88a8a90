"""What the lab page shows, ROS-free: frames for the browser, the scale bar, every node's
status and the curves of a run.

The node (``sem_dashboard.node``) feeds it messages converted to plain values; the server
(``sem_dashboard.server``) sends what it builds to every open page as JSON and JPEG.
"""

from __future__ import annotations

import math
import os
import time
from collections import deque
from dataclasses import dataclass, field

import cv2
import numpy as np

from sem_core.image import bin_down, binning_for

__all__ = ['Board', 'Curve', 'encode_frame', 'lower_priority']

def lower_priority(increment: int) -> int:
    """Add ``increment`` to this process' nice value (a viewer must not take CPU from the
    loops it shows); the resulting nice value."""
    return os.nice(int(increment)) if increment > 0 else os.nice(0)


def encode_frame(image: np.ndarray, max_side: int = 512, quality: int = 85) -> tuple[bytes,
                                                                                   float]:
    """A mono8 or mono16 frame as JPEG, its longer side at most ``max_side`` (binned by a
    whole factor, ``sem_core.image.bin_down``; 16-bit frames stretched to 8 bits between
    their 0.1 and 99.9 percentiles); with the factor from the frame's pixels to the JPEG's."""
    a = np.asarray(image)
    if a.ndim != 2 or a.size == 0:
        raise ValueError(f'a frame of shape {a.shape} is not a grey image')
    if a.dtype != np.uint8:
        lo, hi = np.percentile(a, (0.1, 99.9))
        a = np.clip((a.astype(np.float32) - lo) * (255.0 / max(hi - lo, 1.0)), 0, 255)
        a = a.astype(np.uint8)
    h, w = a.shape
    k = binning_for(w, h, max_side)
    a = bin_down(a, k)
    ok, buf = cv2.imencode('.jpg', a, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError('the frame could not be encoded as JPEG')
    return buf.tobytes(), 1.0 / k


@dataclass
class Curve:
    """One plot: (x, y) points, at most ``size`` of them, cleared when a new job starts."""

    x_label: str
    y_label: str
    size: int = 600
    points: deque = field(default_factory=deque)
    job: str = ''

    def add(self, x: float, y: float, job: str = '') -> bool:
        """Add a point (non-finite ones are dropped); a new ``job`` starts the curve anew.
        True when the point was kept."""
        if job != self.job:
            self.points.clear()
            self.job = job
        if not (math.isfinite(x) and math.isfinite(y)):
            return False
        self.points.append((float(x), float(y)))
        while len(self.points) > self.size:
            self.points.popleft()
        return True

    def as_dict(self) -> dict:
        return {'x_label': self.x_label, 'y_label': self.y_label, 'job': self.job,
                'points': [list(p) for p in self.points]}


@dataclass
class Board:
    """Every node's last status (name, level, message, values) and the run's curves:
    sharpness against the working distance during an autofocus, the servo's image error
    against time, the calibration's centring residual against its configurations."""

    statuses: dict = field(default_factory=dict)
    curves: dict = field(default_factory=lambda: {
        'autofocus': Curve('working distance [mm]', 'sharpness'),
        'servo': Curve('time [s]', 'error [px]'),
        'calibration': Curve('configurations done', 'centring residual [px]'),
    })
    t0: float | None = None          # ROS time of the first frame or status (the plots' origin)

    def status(self, topic: str, name: str, level: str, message: str, values: dict,
               t: float) -> list[str]:
        """Record a status; the names of the curves it changed."""
        self.statuses[topic] = {'topic': topic, 'name': name, 'level': level,
                                'message': message, 'values': values,
                                'received': time.time()}
        changed = []
        job = values.get('job', '')
        if topic.startswith('/autofocus/') and message in ('running', 'converged'):
            wd, s = _number(values.get('working_distance')), _number(values.get('sharpness'))
            if self.curves['autofocus'].add(wd * 1e3, s, job):
                changed.append('autofocus')
        elif topic.startswith('/visual_servo/') and self.t0 is not None:
            if self.curves['servo'].add(t - self.t0, _number(values.get('error_px')),
                                        values.get('reference', '')):
                changed.append('servo')
        elif topic.startswith('/calibration/'):
            done = _number(values.get('configurations_done'))
            res = _number(values.get('residual_px'))
            if self.curves['calibration'].add(done, res, job):
                changed.append('calibration')
        return changed

    def clock(self, t: float) -> None:
        """A frame's ROS time, or a status's arrival: the plots' origin is the earliest after
        the clock started (time 0 is a clock that has not)."""
        if t > 0 and (self.t0 is None or t < self.t0):
            self.t0 = t


def _number(value) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan
