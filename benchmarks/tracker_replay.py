"""The tracker replayed on the frames of recorded calibration runs: how close each leg came to
losing the object.

A main job (``scripts/main.sh``, the point-link calibration) records every frame in its bag.
This replays them, in order, through ``visual_servo_node.tracking.HomographyTracker`` with the
calibration experiment's parameters (config/visual_servo_node.yaml, then
config/calibration_experiment/visual_servo_node.yaml), from the frame on which the node took
its reference (the last frame before the first ``/visual_servo/status`` with inliers), and
prints, per run, the fewest inliers between two recorded configurations and where: the margin
above ``min_inliers`` that a leg left. The same frames go through the tracker twice in one
process: the shipped rules and the rules before stop 41 (a keyframe below 60 % of the
keyframe's features only: no sudden-loss keyframe, no top-up at rest; the baseline). Open
loop: the frames are those the run saw, so a rule that would have changed the servo's
commands is judged on the motion that the run's own tracker caused.

  .venv/bin/python benchmarks/tracker_replay.py runs/*-calibration
"""

from __future__ import annotations

import argparse
import bisect
import sys
from pathlib import Path

import cv2
import numpy as np
import yaml

from sem_core.bag import BagReader, deserialize
from sem_core.image import image_to_array
from sem_experiments.steps import values
from visual_servo_node import tracking
from visual_servo_node.tracking import HomographyTracker

ROOT = Path(__file__).resolve().parents[1]
RULES = {'shipped': (tracking.KEY_FRACTION, tracking.SUDDEN_LOSS, tracking.TOP_UP),
         'before': (0.6, 0.0, 0.0)}


def parameters() -> dict:
    p: dict = {}
    for f in ('config/visual_servo_node.yaml',
              'config/calibration_experiment/visual_servo_node.yaml'):
        for block in yaml.safe_load((ROOT / f).read_text()).values():
            p.update(block.get('ros__parameters', {}))
    return p


def recorded(run: Path):
    """(frames [(t, image)], configuration times, index of the reference frame)."""
    frames, conf_t, ref_t = [], [], None
    with BagReader(run / 'bag') as bag:
        for m in bag.messages(['/sem/image', '/visual_servo/status',
                               '/calibration/configuration']):
            t = m.stamp_ns * 1e-9
            if m.topic == '/calibration/configuration':
                conf_t.append(t)
                continue
            msg = deserialize(m.data, m.msgtype)
            if m.topic == '/sem/image':
                frames.append((t, image_to_array(msg)))
            elif ref_t is None and int(values(msg).get('inliers', 0)) > 0:
                ref_t = t
    if ref_t is None or not frames or frames[0][0] >= ref_t:
        raise ValueError(f'{run}: no reference taken in the bag')
    return frames, conf_t, max(i for i, (t, _) in enumerate(frames) if t < ref_t)


def replay(frames, conf_t, i0, p, rules: tuple[float, float, float]) -> dict:
    tracking.KEY_FRACTION, tracking.SUDDEN_LOSS, tracking.TOP_UP = rules
    cv2.setRNGSeed(0)
    h, w = frames[i0][1].shape
    tr = HomographyTracker(frames[i0][1], ((w - 1) / 2, (h - 1) / 2), p['feature_radius'],
                           p['max_features'], p['min_inliers'], ransac_px=p['ransac_px'],
                           segment=p['object_segmentation'])
    fewest: dict[int, int] = {}
    lost = ''
    for t, img in frames[i0 + 1:]:
        res = tr.update(img)
        leg = bisect.bisect(conf_t, t)
        fewest[leg] = min(fewest.get(leg, 10 ** 6), res.inliers)
        if not res.ok:
            lost = f'lost after configuration {leg}: {res.reason}'
            break
    worst = min(fewest, key=lambda k: fewest[k])
    return dict(reference=tr.ref_count, fewest=fewest[worst], where=worst, lost=lost,
                keyframes=tr.redetections, top_ups=tr.top_ups)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('runs', nargs='+', type=Path, help='run directories holding bag/')
    args = ap.parse_args()
    p = parameters()
    print(f"feature_radius {p['feature_radius']} px, min_inliers {p['min_inliers']}, "
          f"rules: shipped {RULES['shipped']}, before {RULES['before']} "
          '(KEY_FRACTION, SUDDEN_LOSS, TOP_UP)')
    worst = {k: [] for k in RULES}
    for run in args.runs:
        try:
            frames, conf_t, i0 = recorded(run)
        except Exception as exc:     # a bag that is not a calibration run: say so, go on
            print(f'{run.name}: skipped ({exc})')
            continue
        line = [f'{run.name}: {len(frames) - i0 - 1} frames, {len(conf_t)} configurations;']
        for name, rules in RULES.items():
            r = replay(frames, conf_t, i0, p, rules)
            worst[name].append(r['fewest'])
            lost = f"; {r['lost']}" if r['lost'] else ''
            line.append(f"{name}: fewest {r['fewest']} inliers (after configuration "
                        f"{r['where']}) of a reference {r['reference']}, {r['keyframes']} "
                        f"keyframes ({r['top_ups']} top-ups){lost};")
        print(' '.join(line))
    if not worst['shipped']:
        return 1
    a, b = np.array(worst['shipped']), np.array(worst['before'])
    print(f'fewest inliers in a leg over {len(a)} runs: shipped {a.min()}–{a.max()} '
          f'(median {np.median(a):g}), before {b.min()}–{b.max()} (median {np.median(b):g}); '
          f'margin above min_inliers {p["min_inliers"]}: shipped {a.min() - p["min_inliers"]}, '
          f'before {b.min() - p["min_inliers"]}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
