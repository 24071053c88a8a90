"""Render one SEM frame of every scene into docs/scenes/<name>.png.

    .venv/bin/python scripts/scene_images.py

Each scene at the magnification its paper uses, 512 × 512 px, 180 ns dwell, 100 pA, shot
noise on, focused on the scene's reference surface.
"""

from __future__ import annotations

from pathlib import Path

import cv2

from sem_camera_node.backends.sim import SimBackend, SimClock, SimSettings

ROOT = Path(__file__).resolve().parents[1]
# scene: (magnification, dwell) — the paper's magnification for it
SETTINGS = {
    'sphere': 4850.0, 'particles': 25000.0, 'steps': 3800.0, 'cantilever': 8300.0,
    'inclined': 5300.0, 'grid': 4850.0, 'grid_squares': 4850.0,
}


class Clock(SimClock):
    t = 0.0

    def now(self):
        return self.t

    def sleep_until(self, t):
        self.t = max(self.t, t)
        return True


def main() -> None:
    out = ROOT / 'docs' / 'scenes'
    out.mkdir(parents=True, exist_ok=True)
    for path in sorted((ROOT / 'config' / 'scenes').glob('*.yaml')):
        mag = SETTINGS.get(path.stem, 8300.0)
        sem = SimBackend(SimSettings(path, magnification=mag), Clock())
        focus = sem.acquire(64, 64, 180e-9).truth['best_focus_wd']
        sem.set_working_distance(focus)
        sem.degauss()
        img = sem.acquire(512, 512, 180e-9).image
        cv2.imwrite(str(out / f'{path.stem}.png'), img)
        print(f'{path.stem}: ×{mag:g}, WD {focus * 1e3:.4f} mm -> {out / (path.stem + ".png")}')


if __name__ == '__main__':
    main()
