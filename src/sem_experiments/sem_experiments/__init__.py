"""``sem_experiment NAME [options]``: experiments on the simulated graph (scripts/experiment.sh).

Every experiment writes into ``runs/<timestamp>-NAME/`` (or ``--out``): its bag, the log of
every process, ``summary.json`` and, where it has one, a report. It prints its progress as it
goes and exits non-zero, saying why, when a stage fails.
"""

from __future__ import annotations

import argparse
import importlib
import json
import signal
import sys
import time
from pathlib import Path

from sem_core.paths import find_root

__all__ = ['EXPERIMENTS', 'ExperimentFailed', 'main', 'write_summary']

# name -> (module, one-line description)
EXPERIMENTS: dict[str, tuple[str, str]] = {
    'calibration': ('sem_experiments.calibration',
                    'the point-link calibration paper end to end: autofocus, acquisition of '
                    'N configurations, solve, open-loop validation (main job)'),
    'autofocus': ('sem_experiments.autofocus',
                  'global autofocus on the simulated SEM: servo, model and Adam against the '
                  'iterative search (frames, time, focus error against truth)'),
    'depth': ('sem_experiments.depth',
              'depth control from focus: the cantilever lowered onto the micro-part\'s depth of '
              'field, 5 runs from different heights (final-depth spread against truth)'),
    'ibvs': ('sem_experiments.ibvs',
             'image-based visual servoing on the optical microscope: micropositioning from an '
             'offset, then tracking a moving target (uncalibrated, RLS)'),
    'stereo': ('sem_experiments.stereo',
               'two-camera position-based visual servoing: stereo calibration, then the object '
               'brought back in 3-D'),
    'topography': ('sem_experiments.topography',
                   'depth from focus over the frame: step heights of the step sample and the '
                   'inclination of a plane, against the scenes'),
    'recordings': ('sem_experiments.recordings',
                   'make the small recordings of the replay tests (scripts/make_recordings.sh '
                   'writes them into tests/data/replay)'),
    'graph': ('sem_experiments.graph_check',
              'start every node and the recorder, record the graph, list what was recorded'),
}


class ExperimentFailed(Exception):
    """A stage failed; the message says which and why. ``measured``: the figures the run had
    already measured (they go into summary.json with the error)."""

    def __init__(self, message: str, measured: dict | None = None):
        super().__init__(message)
        self.measured = dict(measured or {})


def write_summary(out: Path, summary: dict) -> Path:
    path = out / 'summary.json'
    path.write_text(json.dumps(summary, indent=2, sort_keys=True) + '\n')
    return path


SAID: list[str] = []          # this run's progress lines (the report of a failed run)


def say(text: str) -> None:
    line = f'[{time.strftime("%H:%M:%S")}] {text}'
    SAID.append(line)
    print(line, flush=True)


def _failure_report(out: Path, name: str, error: str, measured: dict) -> None:
    """A report also for a run that stopped (what ran, where it stopped, why); a failure to
    write it is said, not raised over the run's own error."""
    try:
        from sem_experiments.run_report import write_failure_report
        path = write_failure_report(out, f'{name} experiment', list(SAID), error, measured)
        print(f'[{time.strftime("%H:%M:%S")}] report of the failed run: {path}', flush=True)
    except Exception as exc:                    # the run's own error comes first
        print(f'[{time.strftime("%H:%M:%S")}] no report of the failed run: {exc}', flush=True)


def _interrupt(signum, frame):
    raise KeyboardInterrupt(f'signal {signum}')


def main(argv: list[str] | None = None) -> int:
    # SIGTERM (a CI timeout, kill) stops every process of the graph as Ctrl-C does
    signal.signal(signal.SIGTERM, _interrupt)
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] in ('--list', '-l'):
        for name, (_, text) in EXPERIMENTS.items():
            print(f'{name:12s} {text}')
        return 0
    if not argv or argv[0] not in EXPERIMENTS:
        known = ', '.join(EXPERIMENTS)
        got = argv[0] if argv else '(none)'
        print(f'sem_experiment: unknown experiment {got}; known: {known}', file=sys.stderr)
        return 2
    name = argv[0]
    module = importlib.import_module(EXPERIMENTS[name][0])
    parser = argparse.ArgumentParser(prog=f'experiment.sh {name}',
                                     description=EXPERIMENTS[name][1])
    parser.add_argument('--out', type=Path, default=None,
                        help='output directory (default runs/<timestamp>-NAME)')
    module.add_arguments(parser)
    args = parser.parse_args(argv[1:])
    out = args.out or find_root() / 'runs' / f'{time.strftime("%Y%m%d-%H%M%S")}-{name}'
    if out.exists() and any(out.iterdir()):
        print(f'sem_experiment: output {out} exists and is not empty', file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    say(f'experiment {name}: output in {out}')
    try:
        summary = module.run(args, out, say)
    except ExperimentFailed as exc:
        say(f'FAILED: {exc}')
        write_summary(out, {**exc.measured, 'experiment': name, 'ok': False,
                            'error': str(exc)})
        _failure_report(out, name, str(exc), exc.measured)
        return 1
    except KeyboardInterrupt:
        say('interrupted; every process was stopped')
        write_summary(out, {'experiment': name, 'ok': False, 'error': 'interrupted'})
        _failure_report(out, name, 'interrupted (Ctrl-C or SIGTERM)', {})
        return 130
    summary = {'experiment': name, 'ok': True, **summary}
    say(f'summary: {write_summary(out, summary)}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
