"""The smaller experiments end to end (scripts/experiment.sh), shortened: exit code, summary
and report."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

pytestmark = pytest.mark.graph
ROOT = Path(__file__).resolve().parents[1]


def experiment(tmp_path, *args: str, timeout: float = 300) -> dict:
    out = tmp_path / 'run'
    proc = subprocess.run([str(ROOT / 'scripts' / 'experiment.sh'), *args, '--out', str(out)],
                          capture_output=True, text=True, timeout=timeout)
    print(proc.stdout[-3000:])
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['ok'] is True
    assert (out / 'bag' / 'metadata.yaml').is_file()
    return summary | {'out': out}


def test_autofocus_experiment_focuses_within_a_quarter_dof(tmp_path):
    s = experiment(tmp_path, 'autofocus', '--laws', 'model', 'search', '--starts', '3e-4')
    assert [r['law'] for r in s['runs']] == ['model', 'search']
    for r in s['runs']:
        assert r['status'] == 'converged'
        assert abs(r['error_m']) <= s['dof_m'] / 4
    assert s['laws']['model']['frames_mean'] < s['laws']['search']['frames_mean']
    report = (s['out'] / 'report' / 'experiment.md').read_text()
    assert '| model | +300 | converged |' in report
    assert (s['out'] / 'report' / 'focus.png').is_file()


def test_an_unknown_experiment_and_a_used_output_are_refused(tmp_path):
    bad = subprocess.run([str(ROOT / 'scripts' / 'experiment.sh'), 'no_such'],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and 'unknown experiment no_such' in bad.stderr
    (tmp_path / 'used').mkdir()
    (tmp_path / 'used' / 'x').write_text('')
    used = subprocess.run([str(ROOT / 'scripts' / 'experiment.sh'), 'autofocus', '--out',
                           str(tmp_path / 'used')], capture_output=True, text=True, timeout=60)
    assert used.returncode == 2 and 'not empty' in used.stderr


# Every experiment that `scripts/experiment.sh --list` shows, in a short variant, so that no
# change breaks one unseen (a stale import once stopped `stereo` at once from a fresh clone
# while the README listed it as working). The autofocus one has its own test above.
SHORT = {
    'calibration': ('--stop-after', 'focus'),     # the acquisition: test_calibration_node
    'depth': ('--runs', '1', '--heights', '30e-6', '--real-time-factor', '2'),
    'ibvs': ('--period', '6'),
    'stereo': (),
    'topography': (),
    'recordings': ('--only', 'focus_sweep'),
    'graph': ('--duration', '2'),
}


def test_every_listed_experiment_has_a_test():
    listed = subprocess.run([str(ROOT / 'scripts' / 'experiment.sh'), '--list'],
                            capture_output=True, text=True, timeout=60)
    assert listed.returncode == 0, listed.stderr
    names = {line.split()[0] for line in listed.stdout.splitlines() if line.strip()}
    assert names == set(SHORT) | {'autofocus'}, names


@pytest.mark.parametrize('name', list(SHORT))
def test_the_experiment_runs_to_its_summary(tmp_path, name):
    out = tmp_path / 'run'
    proc = subprocess.run([str(ROOT / 'scripts' / 'experiment.sh'), name, *SHORT[name],
                           '--out', str(out)], capture_output=True, text=True, timeout=400)
    print(proc.stdout[-1500:])
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['ok'] is True and summary['experiment'] == name
    if name != 'calibration':                 # it records from the acquisition on
        assert list(out.rglob('metadata.yaml')), 'no bag written'
    if name == 'stereo':                      # (the visual servo's only stereo test)
        assert max(summary['calibration_residual_m']) < 1e-6, summary
        assert max(summary['final_error_px']) < 1.0, summary      # by /sim/sem_truth
    if name == 'graph':                       # every topic recorded, bar the viewers' copy
        topics = summary['topics']
        assert {'/sem/image', '/sem/state', '/joint_states'} <= set(topics), topics
        assert '/sem/preview' not in topics, topics
