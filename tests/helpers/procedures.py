"""Carrying out a calibration procedure in a test: the node's part played by a function."""

from __future__ import annotations


def carry_out(procedure, answer, max_steps: int = 1_000_000):
    """Every step of ``procedure`` answered by ``answer(step)``, as the calibration node's
    dispatcher does; returns the kinds seen and the procedure's value."""
    kinds, result = [], None
    for _ in range(max_steps):
        try:
            step = procedure.send(result)
        except StopIteration as stop:
            return kinds, stop.value
        kinds.append(step.kind)
        result = answer(step)
    raise AssertionError(f'the procedure did not end within {max_steps} steps')
