"""Frames of the SEM contract: each ``sem/image`` paired with its ``sem/state`` by stamp.

The camera publishes an image and its column state with the same ``header.stamp``; the two
arrive on separate topics in either order. ``FrameSync`` holds a few of each, hands every
matched pair to a callback as a ``Frame`` (pixel array and state dictionary), and refuses
with one rate-limited warning per kind: unsupported encodings, frames without a state of
their stamp, states missing a needed field, sizes that disagree with the state, malformed
images. Used by every node that reads images (autofocus, visual servo, calibration).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np
from sensor_msgs.msg import Image, JointState

from sem_core.image import ImageError
from sem_ros.conversions import image_to_array, stamp_ns

__all__ = ['ENCODINGS', 'Frame', 'FrameSync']

ENCODINGS = ('mono8', 'mono16')


@dataclass
class Frame:
    image: np.ndarray            # (h, w) uint8 or uint16
    state: dict[str, float]      # the column state, by name
    stamp_ns: int
    msg: Image
    binning: int = 1             # frame pixels per image pixel (``sem/preview``: 1 or more)

    @property
    def t(self) -> float:
        return self.stamp_ns * 1e-9


class FrameSync:
    def __init__(self, on_frame: Callable[[Frame], None], warn: Callable[[str, str], None],
                 required: Iterable[str] = ('working_distance', 'pixel_size'),
                 encodings: tuple[str, ...] = ENCODINGS, depth: int = 8,
                 binned: bool = False):
        """``binned``: images may be the frame binned by a whole factor (``sem/preview``,
        its state the frame's), the factor kept in ``Frame.binning``."""
        self.on_frame, self.warn = on_frame, warn
        self.binned = binned
        self.required = tuple(required)
        self.encodings = encodings
        self.images: deque[Image] = deque(maxlen=depth)
        self.states: deque[JointState] = deque(maxlen=depth)

    def image(self, msg: Image) -> None:
        if msg.encoding not in self.encodings:
            self.warn('encoding', f'skipping frames of encoding {msg.encoding!r} '
                                  f'(accepted: {", ".join(self.encodings)})')
            return
        self.images.append(msg)
        self._pair()

    def state(self, msg: JointState) -> None:
        self.states.append(msg)
        self._pair()

    def _pair(self) -> None:
        while self.images:
            img = self.images[0]
            t = stamp_ns(img.header.stamp)
            match = next((s for s in self.states if stamp_ns(s.header.stamp) == t), None)
            if match is None:
                newer = any(stamp_ns(s.header.stamp) > t for s in self.states)
                if newer or len(self.images) >= self.images.maxlen:
                    self.images.popleft()
                    self.warn('state', 'skipping a frame without a state of its stamp')
                    continue
                return
            self.images.popleft()
            frame = self._convert(img, match, t)
            if frame is not None:
                self.on_frame(frame)

    def _convert(self, img: Image, state_msg: JointState, t: int) -> Frame | None:
        state = dict(zip(state_msg.name, state_msg.position, strict=False))
        missing = [k for k in self.required if k not in state]
        if missing:
            self.warn('fields', f'skipping frames: state lacks {", ".join(missing)}')
            return None
        bad = [k for k in self.required if not math.isfinite(state[k])]
        if bad:
            self.warn('finite', f'skipping frames: state {", ".join(bad)} not finite')
            return None
        binning = 1
        if 'width' in state:
            size = (state['width'], state.get('height', 0.0))
            if not all(math.isfinite(v) for v in size):
                self.warn('size-finite', f'skipping frames: state width × height {size[0]} × '
                                  f'{size[1]} not finite')
                return None
            w, h = int(size[0]), int(size[1])
            if self.binned and img.width > 0:
                binning = max(1, round(w / img.width))
            if (w // binning, h // binning) != (img.width, img.height):
                self.warn('size', f'skipping a {img.width}×{img.height} frame whose state '
                                  f'says {w}×{h}' + (' (binned by a whole factor)'
                                                      if self.binned else ''))
                return None
        try:
            arr = image_to_array(img, self.encodings)
        except ImageError as exc:
            self.warn('image', f'skipping a bad frame: {exc}')
            return None
        return Frame(arr, state, t, img, binning)
