"""Run autofocus jobs against the simulated SEM column directly, without ROS.

Used by the autofocus tests and benchmarks/autofocus.py: the same laws and job as the node,
closed on the same simulator, on a virtual clock (so a run of 60 frames takes a second).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from autofocus_node.depth import TopographySweep
from autofocus_node.job import FocusJob
from autofocus_node.laws import LAWS, FocusContext, Sample
from autofocus_node.sharpness import sharpness
from sem_camera_node.backends.sim import SimBackend, SimSettings, VirtualClock
from sem_core.optics import depth_of_field

ROOT = Path(__file__).resolve().parents[2]



def column(scene: str, magnification: float, seed: int = 0, scenes_dir: Path | None = None,
           **settings) -> SimBackend:
    path = (scenes_dir or ROOT / 'config' / 'scenes') / f'{scene}.yaml'
    return SimBackend(SimSettings(path, magnification=magnification, seed=seed, **settings),
                      VirtualClock())


@dataclass
class Run:
    law: str
    status: str
    frames: int
    result: float | None
    lens_wd: float
    best_focus: float
    dof: float
    seconds: float           # scan time of all frames (simulated)
    samples: list

    @property
    def error(self) -> float:
        """Where the lens focuses minus where it should (m)."""
        return self.lens_wd - self.best_focus


def run_law(sem: SimBackend, law: str, start_wd: float, roi=None, size: int = 512,
            dwell: float = 180e-9, measure: str = 'normalized_variance', wd_min=3e-3,
            wd_max=50e-3, timeout: float = 600.0, **law_args) -> Run:
    sem.set_working_distance(start_wd)
    first = sem.acquire(size, size, dwell)
    dof = depth_of_field(sem.s.aperture, start_wd, first.state.magnification, size,
                         sem.s.screen_width)
    ctx = FocusContext(dof, wd_min, wd_max, sem.s.focus_scale)
    job = FocusJob(LAWS[law](ctx, **law_args), ctx, start_wd, sem.clock.now(), timeout)
    t0 = sem.clock.now()
    cmd = job.begin(Sample(start_wd, sharpness(first.image, measure, roi)))
    acq = first
    while cmd is not None:
        sem.set_working_distance(cmd.wd)
        acq = sem.acquire(size, size, dwell)
        cmd = job.on_sample(Sample(cmd.wd, sharpness(acq.image, measure, roi), cmd.step),
                            sem.clock.now())
    return Run(law, job.status, job.frames, job.result, sem.lens_working_distance(),
               acq.truth['best_focus_wd'], dof, sem.clock.now() - t0, job.history)


def sweep(sem: SimBackend, lo: float, hi: float, step: float, window=(64, 64), size=512):
    """A topography sweep from below (lo − 30 µm first) through [lo, hi]."""
    topo = TopographySweep(lo, hi, step, window)
    sem.set_working_distance(lo - 30e-6)
    while (wd := topo.next_wd()) is not None:
        sem.set_working_distance(wd)
        topo.add(wd, sem.acquire(size, size, 180e-9).image)
    px = sem.acquire(size, size, 180e-9).state.pixel_size
    return topo, px
