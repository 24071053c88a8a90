"""Centring over ROS, judged by the simulator's truth: does the object go where it is sent?

The real graph with the shipped configurations (robot_driver_node, sem_camera_node: the sphere
at ×8300, 512², 180 ns; autofocus_node; visual_servo_node in ``center_homography``) in wall
time, i.e. at real-time factor 1. The servo takes its reference on the sphere and is enabled;
targets are then sent on ``/visual_servo/target`` relative to the tracked point at the
reference, and every frame's true image position of the sphere (``/sim/sem_truth``
``object_u``, ``object_v``) is compared with the target carried into truth by the offset
between truth and tracked point at the reference. The node's own error is printed beside it.

Protocol (issue 19's targets): one target step of 36 px (+30, −20): time until the true
object is and stays within 0.3 px (target ≤ 3 s); that target held 60 s: true drift, the
change of the mean true position between the first and the last 2 s (target ≤ 0.2 px), and
the largest excursion; 20 random target steps of up to 100 px (seeded), 6 s each: the true
final error, the mean over the last 0.5 s of each (target: the largest ≤ 0.5 px).
The whole protocol runs twice in one process: with the object segmented from the reference
frame (the default) and with features from the whole disc of ``feature_radius`` (baseline;
``object_segmentation:=false``), and the ratios are printed.

  ROS_DOMAIN_ID=70 .venv/bin/python benchmarks/centring.py [--hold 60] [--steps 20]
      [--only segmented|disc]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PointStamped, Vector3Stamped
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool

from sem_experiments.ibvs import uv
from sem_experiments.run_report import header_seconds
from sem_experiments.steps import call, servo_ready, values
from sem_ros.conversions import stamp_ns
from sem_ros.graph import Graph

ROOT = Path(__file__).resolve().parents[1]
PX = 0.29 / (8300 * 512)                 # pixel size [m]


class Run:
    """One graph; targets in the tracker's frame, errors against truth."""

    def __init__(self, graph: Graph, segmented: bool):
        self.g = graph
        self.truth = graph.probe.subscribe('/sim/sem_truth', JointState)
        self.obj = graph.probe.subscribe('/visual_servo/object', PointStamped)
        self.err = graph.probe.subscribe('/visual_servo/error', Vector3Stamped)
        self.status = graph.probe.subscribe('/visual_servo/status', DiagnosticStatus,
                                            latched=True)
        graph.probe.publisher('/visual_servo/target', PointStamped)
        graph.start_node('robot_driver_node')
        graph.start_node('sem_camera_node')
        graph.start_node('autofocus_node')
        graph.start_node('visual_servo_node', '-p',
                         f'object_segmentation:={"true" if segmented else "false"}')
        servo_ready([self.truth], self.status, frames=20)
        time.sleep(2.0)                   # the camera draws the robot-held object at its pose
        said = call(graph, '/visual_servo/set_reference', retry_on='stale', patience=30)
        print(f'  set_reference: {said}', flush=True)
        self.obj.wait_count(len(self.obj) + 10, timeout=30)
        self.offset = self._offset()      # truth − tracked at the reference
        self.ref = np.array([self.obj.last.point.x, self.obj.last.point.y])
        call(graph, '/visual_servo/enable', srv=SetBool, data=True)
        self.steps: list[tuple[float, np.ndarray]] = []     # (stamp s, target, tracked frame)

    def _offset(self) -> np.ndarray:
        by = {stamp_ns(m.header.stamp): uv(m) for m in self.truth.messages[-60:]}
        d = [by[stamp_ns(o.header.stamp)] - [o.point.x, o.point.y]
             for o in self.obj.messages[-10:] if stamp_ns(o.header.stamp) in by]
        if not d:
            raise RuntimeError('no tracked frame matched a truth frame by stamp')
        return np.mean(d, axis=0)

    def target(self, rel) -> None:
        tgt = self.ref + np.asarray(rel, dtype=float)
        msg = PointStamped()
        msg.header.stamp = self.g.probe.node.get_clock().now().to_msg()
        msg.point.x, msg.point.y = float(tgt[0]), float(tgt[1])
        self.g.probe.publish('/visual_servo/target', msg)
        self.steps.append((header_seconds(msg), tgt))

    def errors(self, t0: float, t1: float):
        """(stamp s, true error px, vector) of the frames stamped in [t0, t1) against the
        target sent at t0."""
        tgt = next(t for s, t in reversed(self.steps) if s <= t0 + 1e-9)
        out = []
        for m in self.truth.messages:
            t = header_seconds(m)
            if t0 <= t < t1:
                e = uv(m) - (tgt + self.offset)
                out.append((t, float(np.hypot(*e)), e))
        return out

    def node_error_px(self, t0: float, t1: float) -> float:
        e = [math.hypot(m.vector.x, m.vector.y) / PX for m in self.err.messages
             if t0 <= header_seconds(m) < t1]
        return float(np.mean(e)) if e else math.nan


def settle_time(errs, t0: float, tol: float) -> float:
    """Time from t0 after which every error stays within tol (inf if the last is out)."""
    last_out = t0
    for t, e, _ in errs:
        if e > tol:
            last_out = t
    if not errs or errs[-1][1] > tol:
        return math.inf
    return last_out - t0


def protocol(segmented: bool, hold: float, n_steps: int, out: Path) -> dict:
    label = 'segmented object' if segmented else 'whole disc (baseline)'
    print(f'\n## {label}', flush=True)
    with Graph(out / ('segmented' if segmented else 'disc')) as g:
        r = Run(g, segmented)
        print(f'  truth − tracked at the reference: ({r.offset[0]:+.2f}, {r.offset[1]:+.2f}) px')
        time.sleep(2.0)
        now = g.probe.node.get_clock().now
        # one step of 36 px, then the hold
        r.target((30.0, -20.0))
        t0 = r.steps[-1][0]
        time.sleep(10.0)                  # the step settles; the hold is judged after it
        t_hold = now().nanoseconds * 1e-9
        time.sleep(hold)
        t_end = now().nanoseconds * 1e-9
        step = r.errors(t0, t_hold)
        st = settle_time(step, t0, 0.3)
        held = r.errors(t_hold, t_end)
        pos = np.array([e[2] for e in held])
        first = pos[[i for i, e in enumerate(held) if e[0] < t_hold + 2.0]].mean(axis=0)
        last = pos[[i for i, e in enumerate(held) if e[0] >= t_end - 2.0]].mean(axis=0)
        drift = float(np.hypot(*(last - first)))
        excursion = max(e[1] for e in held)
        mean_hold = float(np.mean([e[1] for e in held]))
        print(f'- step of 36.1 px: within 0.3 px (and staying) after {st:.2f} s (target ≤ 3 s); '
              f'node\'s own error over the hold {r.node_error_px(t_hold, t_end):.3f} px')
        print(f'- held {hold:.0f} s: true drift {drift:.3f} px (target ≤ 0.2), mean true error '
              f'{mean_hold:.3f} px, largest {excursion:.3f} px, {len(held)} frames')
        # random steps
        rng = np.random.default_rng(19)
        rel = np.array([30.0, -20.0])
        finals, settles = [], []
        for _ in range(n_steps):
            while True:
                d = rng.uniform(-1, 1, 2)
                d *= rng.uniform(5.0, 100.0) / np.hypot(*d)
                cand = rel + d
                if np.all(np.abs(cand) <= 150.0):       # stays well inside the frame
                    break
            rel = cand
            r.target(rel)
            ts = r.steps[-1][0]
            time.sleep(6.0)
            te = now().nanoseconds * 1e-9
            errs = r.errors(ts, te)
            tail = [e[1] for e in errs if e[0] >= te - 0.5]
            finals.append(float(np.mean(tail)) if tail else math.nan)
            settles.append(settle_time(errs, ts, 0.5))
        finals = np.array(finals)
        print(f'- {n_steps} random steps (5–100 px): true final error mean '
              f'{np.nanmean(finals):.3f} px, largest {np.nanmax(finals):.3f} px (target ≤ 0.5); '
              f'within 0.5 px after median {np.median(settles):.2f} s, longest '
              f'{max(settles):.2f} s')
        status = values(r.status.last)
        print(f'  status: {r.status.last.message}, inliers {status.get("inliers")}')
    return {'settle': st, 'drift': drift, 'hold_mean': mean_hold, 'final_max':
            float(np.nanmax(finals)), 'final_mean': float(np.nanmean(finals))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--hold', type=float, default=60.0, help='hold time [s]')
    ap.add_argument('--steps', type=int, default=20, help='random target steps')
    ap.add_argument('--only', choices=['segmented', 'disc'], default=None)
    ap.add_argument('--out', type=Path, default=Path('/tmp/sem_centring_benchmark'))
    a = ap.parse_args(argv)
    t0 = time.monotonic()
    res = {}
    for seg in (True, False):
        if a.only and a.only != ('segmented' if seg else 'disc'):
            continue
        res[seg] = protocol(seg, a.hold, a.steps, a.out)
    if len(res) == 2:
        s, b = res[True], res[False]
        print(f'\nratios segmented / whole disc: settle {s["settle"] / b["settle"]:.2f}, drift '
              f'{s["drift"] / max(b["drift"], 1e-9):.2f}, hold mean '
              f'{s["hold_mean"] / b["hold_mean"]:.2f}, largest final '
              f'{s["final_max"] / b["final_max"]:.2f}')
    print(f'(total {time.monotonic() - t0:.0f} s)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
