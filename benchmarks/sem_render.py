"""Benchmark: simulated-SEM render time per frame, on one core.

    .venv/bin/python benchmarks/sem_render.py [--frames N]

Prints, per scene and frame size (the robot-held scenes also with the robot moving), the
median time of projection (ray casting, yield, edges), defocus blur and noise/detector, and
the ratio of the total to the physical scan time of the
same frame at 180 ns dwell (the simulator is faster than the microscope when it is < 1).
Targets (issues 3 and 23): 512² in <= 20 ms for every scene, 1024² in <= 80 ms.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault('OMP_NUM_THREADS', '1')
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import cv2
import numpy as np

from sem_camera_node.backends.sim import SimBackend, SimClock, SimSettings
from sem_core.paths import find_root
from sem_core.transforms import Pose

SCENES = {  # scene: (magnification, working distance): the papers' settings for each
    'sphere': (4850.0, 9.595e-3),
    'particles': (25000.0, 9.6e-3),
    'steps': (3800.0, 9.59e-3),
    'cantilever': (8300.0, 9.61e-3),
    'inclined': (5300.0, 9.6e-3),
    'grid': (4850.0, 9.6e-3),
}


class Clock(SimClock):
    t = 0.0

    def now(self):
        return self.t

    def sleep_until(self, t):
        self.t = max(self.t, t)
        return True


def measure(scene: str, size: int, frames: int, moving: bool = False) -> dict[str, float]:
    """``moving``: the robot-held objects move by 10 nm every frame (cast again each frame;
    still, they are cast once and reused)."""
    mag, wd = SCENES[scene]
    step = [0]
    sem = SimBackend(SimSettings(find_root() / 'config' / 'scenes' / f'{scene}.yaml',
                                 magnification=mag, working_distance=wd), Clock(),
                     tcp_pose=lambda t: None if not moving else Pose(
                         home.R, home.p + np.array([1e-8 * step[0], 0.0, 0.0])))
    home = sem.scene.default_tcp_pose
    sem.acquire(size, size, 180e-9)          # scene caches, first-frame set-up
    times = []
    for k in range(frames):
        step[0] = k + 1
        sem.set_working_distance(wd + (k % 3 - 1) * 2e-6)   # the focus moves: no reuse
        times.append(sem.acquire(size, size, 180e-9).timings)
    out = {key: float(np.median([t[key] for t in times])) for key in times[0]}
    out['total'] = float(np.median([sum(t.values()) for t in times]))
    out['scan'] = size * (size * 180e-9 + 20e-6)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--frames', type=int, default=15)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    rows = [(s, 512, False) for s in SCENES] + [
        ('sphere', 512, True), ('cantilever', 512, True), ('grid', 512, True),
        ('cantilever', 256, False), ('cantilever', 1024, False), ('steps', 256, False),
        ('steps', 1024, False)]
    print(f'one core, median of {args.frames} frames, ms per frame')
    print('| scene | size | projection | blur | noise | total | scan at 180 ns | '
          'total/scan |')
    print('|---|---|---|---|---|---|---|---|')
    for scene, size, moving in rows:
        m = measure(scene, size, args.frames, moving)
        label = scene + (', robot moving' if moving else '')
        print(f'| {label} | {size}² | {m["projection"] * 1e3:.1f} | {m["blur"] * 1e3:.1f} | '
              f'{m["noise"] * 1e3:.1f} | {m["total"] * 1e3:.1f} | {m["scan"] * 1e3:.1f} | '
              f'{m["total"] / m["scan"]:.2f} |', flush=True)


if __name__ == '__main__':
    main()
