"""A real microscope through OpenFIBSEM (PyPI ``fibsem``): Thermo Fisher, TESCAN, or its demo.

OpenFIBSEM speaks in horizontal field width (HFW) where the papers speak in magnification;
the two are tied by the screen width: magnification = screen width / HFW. Frames are
electron-beam images at the requested resolution and dwell, stamped (wall time, i.e. ROS
system time) at the middle of the acquisition. OpenFIBSEM has no portable degauss, so none is
offered; the aperture is not read back from every microscope, so the configured value is
reported. The stigmator is OpenFIBSEM's ``stigmation`` (a Point in the microscope's own
units); ``stigmator_scale`` (microscope units per metre of focal difference, measured on the
instrument) maps it to the contract's metres: without it stigmator commands are refused and
/sem/state reports NaN.
"""

from __future__ import annotations

import contextlib
import logging
import math
import tempfile
import time

import numpy as np

from sem_camera_node.backends.base import (
    Acquisition,
    BackendError,
    Capabilities,
    ColumnState,
    SemBackend,
)
from sem_core.optics import SCREEN_WIDTH, FocusStepScale

__all__ = ['MANUFACTURERS', 'FibsemBackend']

# OpenFIBSEM's manufacturers: Thermo Fisher's AutoScript and the TESCAN Automation SDK are
# the vendors' own Python packages, installed from the vendor (not PyPI); Demo needs none
MANUFACTURERS = ('Thermo', 'Tescan', 'Demo')


class FibsemBackend(SemBackend):
    def __init__(self, manufacturer: str, ip_address: str = '',
                 screen_width: float = SCREEN_WIDTH, aperture: float = 100e-6,
                 magnification: float | None = None, stigmator_scale: float = 0.0,
                 **_ignored):
        try:
            from fibsem import utils
            from fibsem.structures import BeamType, ImageSettings, Point
        except ImportError as exc:
            raise BackendError(f'the fibsem package is not installed ({exc}); '
                               'install the extra: SEM_SETUP_EXTRAS=fibsem scripts/setup.sh') \
                from None
        self._BeamType, self._ImageSettings, self._Point = BeamType, ImageSettings, Point
        self.stigmator_scale = float(stigmator_scale)
        self.manufacturer = manufacturer
        self.screen_width = screen_width
        self.aperture = aperture
        self.scale = FocusStepScale()
        logging.getLogger('fibsem').setLevel(logging.WARNING)
        self._session = tempfile.TemporaryDirectory(prefix='fibsem-session-')
        try:
            self.microscope, _ = utils.setup_session(
                session_path=self._session.name, manufacturer=manufacturer,
                ip_address=ip_address or None, setup_logging=False)
        except Exception as exc:
            raise BackendError(f'cannot connect to the {manufacturer} microscope: {exc}') \
                from None
        if magnification is not None:
            self.set_magnification(magnification)

    def capabilities(self) -> Capabilities:
        return Capabilities('fibsem', simulated=self.manufacturer == 'Demo', degauss=False,
                            stigmator=self.stigmator_scale > 0, truth=False, bits=(8,),
                            dwell_range=(25e-9, 1e-3))

    def _get(self, key: str):
        try:
            return self.microscope.get(key, self._BeamType.ELECTRON)
        except Exception as exc:
            raise BackendError(f'reading {key} failed: {exc}') from None

    def _set(self, key: str, value) -> None:
        try:
            self.microscope.set(key, value, self._BeamType.ELECTRON)
        except Exception as exc:
            raise BackendError(f'setting {key} = {value} failed: {exc}') from None

    def working_distance(self) -> float:
        return float(self._get('working_distance'))

    def set_working_distance(self, wd: float) -> None:
        if not (math.isfinite(wd) and wd > 0):
            raise BackendError(f'working distance {wd!r} is not a positive finite number')
        self._set('working_distance', float(wd))

    def magnification(self) -> float:
        return self.screen_width / float(self._get('hfw'))

    def set_magnification(self, magnification: float) -> None:
        if not (math.isfinite(magnification) and magnification > 0):
            raise BackendError(f'magnification {magnification!r} is not positive and finite')
        self._set('hfw', self.screen_width / magnification)

    def stigmator(self) -> tuple[float, float]:
        if self.stigmator_scale <= 0:
            return math.nan, math.nan
        p = self._get('stigmation')
        return float(p.x) / self.stigmator_scale, float(p.y) / self.stigmator_scale

    def set_stigmator(self, x: float, y: float) -> None:
        if self.stigmator_scale <= 0:
            raise BackendError('fibsem: stigmator_scale is not set, so the stigmator units of '
                               'the microscope per metre of focal difference are unknown')
        if not (math.isfinite(x) and math.isfinite(y)):
            raise BackendError(f'stigmator ({x!r}, {y!r}) m is not finite')
        self._set('stigmation', self._Point(x * self.stigmator_scale,
                                             y * self.stigmator_scale))

    def acquire(self, width: int, height: int, dwell_time: float) -> Acquisition:
        hfw = float(self._get('hfw'))
        settings = self._ImageSettings(resolution=(width, height), dwell_time=dwell_time,
                                       hfw=hfw, beam_type=self._BeamType.ELECTRON,
                                       autocontrast=False, save=False)
        t0 = time.time()
        try:
            image = self.microscope.acquire_image(settings)
        except Exception as exc:
            raise BackendError(f'acquisition failed: {exc}') from None
        t1 = time.time()
        data = np.asarray(image.data)
        if data.ndim != 2 or data.shape != (height, width):
            raise BackendError(f'microscope returned an image of shape {data.shape}, '
                               f'asked for {height}×{width}')
        if data.dtype not in (np.uint8, np.uint16):
            data = np.clip(data, 0, 255).astype(np.uint8)
        wd = self.working_distance()
        stig = self.stigmator()
        state = ColumnState(wd, self.screen_width / hfw, hfw / width, dwell_time,
                            self.scale.step(wd), float(self._get('current')), self.aperture,
                            *stig)
        return Acquisition(data, state, 0.5 * (t0 + t1), t1 - t0)

    def abort(self) -> None:
        with contextlib.suppress(Exception):
            self.microscope.stop_acquisition()

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.microscope.disconnect()
        self._session.cleanup()
