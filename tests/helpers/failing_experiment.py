"""An experiment that records a little and then fails (tests/test_run_report.py)."""

from __future__ import annotations

from sem_experiments import ExperimentFailed


def add_arguments(parser) -> None:
    parser.add_argument('--bag-writer', default=None)


def run(args, out, say) -> dict:
    say('focus: global autofocus')
    args.bag_writer(out / 'bag')
    say('acquisition: 3/50 configurations, 0 skipped')
    raise ExperimentFailed('acquisition: visual servo: lost', {'frames_to_focus': 7})
