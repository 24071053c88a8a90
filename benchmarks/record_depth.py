"""What one calibration record's depth error is made of, from an experiment's bag.

    .venv/bin/python benchmarks/record_depth.py RUN_DIR [--noise]

RUN_DIR is an output directory of ``scripts/experiment.sh calibration`` (its ``bag/``). For
each record on ``/calibration/configuration`` it takes the frames of the depth fit's window
(the last ``track_fit_samples`` frames before the record), and

- the node's error: the last ``/autofocus/depth_fit`` before the record minus the true best
  focus (``/sim/sem_truth``) averaged over the window;
- a re-render: the same frames rendered again by the simulator (ROS-free, virtual clock) at
  the record's true TCP pose (``/sim/tcp_pose``), each frame at its commanded working
  distance (``/sem/state``) and its image drift (truth), noise-free unless ``--noise``, then
  fitted as the node fits them (Brenner in the experiment's ROI, ``tracking_peak``).

It prints the standard deviation of both over the records and their correlation: an error the
noise-free re-render reproduces comes from the rendered scene (orientation, position in the
ROI, the probes' working distances), not from noise. Run it before and after a change to the
simulator's optics on the same bag.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

os.environ.setdefault('OMP_NUM_THREADS', '1')

import numpy as np
import yaml

from autofocus_node.laws import Sample, tracking_peak
from autofocus_node.sharpness import sharpness
from sem_core.bag import BagReader, deserialize
from sem_core.optics import depth_of_field_of_pixel
from sem_core.transforms import Pose
from sem_experiments.calibration import camera_settings, sphere_roi
from sem_experiments.focus_sim import column
from sem_experiments.run_report import header_seconds, named

ROOT = Path(__file__).resolve().parents[1]
TOPICS = ['/sem/state', '/sim/sem_truth', '/sim/tcp_pose', '/autofocus/depth_fit',
          '/calibration/configuration']


def params(*parts: str) -> dict:
    return yaml.safe_load((ROOT / 'config' / Path(*parts)).read_text())['/**']['ros__parameters']


def read(bag_dir: Path) -> dict:
    wd, truth, poses, fits, records = {}, {}, [], [], []
    with BagReader(bag_dir) as bag:
        for m in bag.messages(TOPICS):
            msg = deserialize(m.data, m.msgtype)
            t = header_seconds(msg)
            if m.topic == '/sem/state':
                wd[t] = named(msg, 'working_distance')
            elif m.topic == '/sim/sem_truth':
                truth[t] = dict(zip(msg.name, msg.position, strict=True))
            elif m.topic == '/sim/tcp_pose':
                p, o = msg.pose.position, msg.pose.orientation
                poses.append((t, Pose.from_quat([p.x, p.y, p.z], [o.x, o.y, o.z, o.w])))
            elif m.topic == '/autofocus/depth_fit':
                fits.append((t, msg.range))
            else:
                records.append(t)
    return {'wd': wd, 'truth': truth, 'poses': poses, 'fits': fits, 'records': records}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('run', type=Path, help='output directory of the calibration experiment')
    parser.add_argument('--noise', action='store_true', help='re-render with shot noise and '
                        'scan jitter (default: noise-free)')
    args = parser.parse_args()
    cam, exp = params('sem_camera_node.yaml'), camera_settings(ROOT)
    n_fit = int(params('calibration_experiment', 'autofocus_node.yaml')['track_fit_samples'])
    w, h, dwell = int(exp['width']), int(exp['height']), float(exp['dwell_time'])
    roi = sphere_roi(w, h)
    base = cam['robot_base_pose']
    robot_base = Pose.from_xyz_rpy(base[:3], base[3:])
    data = read(args.run / 'bag')
    frames = np.array(sorted(t for t in data['wd'] if t in data['truth']))
    pose_t = np.array([t for t, _ in data['poses']])
    fit_t = np.array([t for t, _ in data['fits']])
    fit_v = np.array([v for _, v in data['fits']])
    node, again = [], []
    for k, t_rec in enumerate(data['records']):
        window = frames[frames <= t_rec][-n_fit:]
        before = fit_t <= t_rec
        if len(window) < n_fit or not before.any():
            continue
        best = float(np.mean([data['truth'][t]['best_focus_wd'] for t in window]))
        pose = data['poses'][max(int(np.searchsorted(pose_t, t_rec)) - 1, 0)][1]
        sem = column(exp['scene'], float(exp['magnification']), seed=1000 + k,
                     drift_rate=0.0, stage_drift=0.0, hysteresis=0.0, noise=args.noise,
                     scan_jitter=5e-9 if args.noise else 0.0, robot_base=robot_base)
        sem.tcp_pose = lambda _t, pose=pose: pose
        samples = []
        for t in window:
            tr = data['truth'][t]                 # the image's shift: beam and stage drift
            sem._drift.value = np.array([tr['drift_x'] + tr.get('stage_x', 0.0),
                                         tr['drift_y'] + tr.get('stage_y', 0.0)])
            sem.set_working_distance(data['wd'][t])
            acq = sem.acquire(w, h, dwell)
            samples.append(Sample(data['wd'][t], sharpness(acq.image, 'brenner', roi)))
        dof = depth_of_field_of_pixel(acq.state.pixel_size, best, sem.s.aperture)
        peak = tracking_peak(samples, n_fit, dof)
        node.append(fit_v[before][-1] - best)
        again.append(math.nan if peak is None else peak - best)
    node_um, again_um = np.array(node) * 1e6, np.array(again) * 1e6
    ok = np.isfinite(again_um)
    kind = 'with noise' if args.noise else 'noise-free'
    print(f'{len(node)} records of {args.run}, ROI {roi}, {n_fit} frames per fit')
    print('| | mean − best focus [µm] | std over records [µm] |')
    print('|---|---|---|')
    print(f'| the node\'s depth fit | {node_um.mean():+.2f} | {node_um.std():.2f} |')
    print(f'| re-rendered ({kind}) | {np.nanmean(again_um):+.2f} | {np.nanstd(again_um):.2f} |')
    corr = np.corrcoef(node_um[ok], again_um[ok])[0, 1] if ok.sum() > 2 else math.nan
    print(f'\ncorrelation of the two over records: {corr:.2f} ({ok.sum()} fitted)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
