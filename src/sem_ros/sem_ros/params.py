"""Parameters declared with descriptors (description, range, choices) and read once.

rclpy enforces numeric ranges itself on every later ``set_parameters``; choices of string
parameters and any cross-check a node registers are enforced by one on-set callback, so that an
out-of-range update is rejected through the callback's result and changes nothing.
"""

from __future__ import annotations

import contextlib
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import yaml
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from sem_ros.runner import StartupError

__all__ = ['Param', 'Parameters', 'check_overrides', 'numbers']

Validator = Callable[[Any], str | None]   # returns the reason for refusal, or None


@dataclass(frozen=True)
class Param:
    """One row of a node's parameter table: what ``Parameters.declare`` takes."""

    name: str
    default: Any
    description: str
    lo: float | None = None
    hi: float | None = None
    choices: Sequence[str] | None = None
    read_only: bool = False
    validate: Validator | None = None


class Parameters:
    """Declares a node's parameters and keeps their current values as attributes."""

    def __init__(self, node: Node):
        self._node = node
        self._validators: dict[str, list[Validator]] = {}
        self._listeners: list[Callable[[dict[str, Any]], None]] = []
        self.values: dict[str, Any] = {}
        self._declaring = False
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._after_set)

    def declare(self, name: str, default: Any, description: str, *,
                lo: float | None = None, hi: float | None = None, step: float = 0.0,
                choices: Sequence[str] | None = None, read_only: bool = False,
                validate: Validator | None = None) -> Any:
        """Declare ``name`` and return its value (from the params file, else ``default``)."""
        desc = ParameterDescriptor(name=name, description=description, read_only=read_only)
        if lo is not None or hi is not None:
            if isinstance(default, bool) or not isinstance(default, (int, float)):
                raise TypeError(f'range given for non-numeric parameter {name}')
            if isinstance(default, int):
                desc.integer_range = [IntegerRange(
                    from_value=int(lo if lo is not None else -2**62),
                    to_value=int(hi if hi is not None else 2**62), step=int(step))]
            else:
                desc.floating_point_range = [FloatingPointRange(
                    from_value=float(lo if lo is not None else -1e300),
                    to_value=float(hi if hi is not None else 1e300), step=float(step))]
        if choices is not None:
            desc.additional_constraints = 'one of: ' + ', '.join(choices)
            self._validators.setdefault(name, []).append(_choice_validator(name, choices))
        if validate is not None:
            self._validators.setdefault(name, []).append(validate)
        wrong = _wrong_type_on_the_command_line(name, default, self._node.get_name()) or \
            _override(self._node, name, default)
        if wrong is not None:
            raise StartupError(f'parameter {name}: {wrong}')
        self._declaring = True
        try:
            value = self._node.declare_parameter(name, default, desc).value
        except (InvalidParameterValueException, InvalidParameterTypeException) as exc:
            raise StartupError(f'parameter {name}: {_reason(exc)}') from None
        finally:
            self._declaring = False
        for check in self._validators.get(name, []):
            reason = check(value)
            if reason is not None:
                raise StartupError(f'parameter {name}={value!r}: {reason}')
        self.values[name] = value
        return value

    def declare_all(self, table: Sequence[Param]) -> None:
        """Declare every parameter of a node's table, in its order."""
        for r in table:
            self.declare(r.name, r.default, r.description, lo=r.lo, hi=r.hi, choices=r.choices,
                         read_only=r.read_only, validate=r.validate)

    def below(self, other: str) -> Validator:
        """Validator: the value stays below parameter ``other`` (once that is declared)."""
        def check(value) -> str | None:
            hi = self.values.get(other)
            return None if hi is None or value < hi else f'must stay below {other} = {hi}'
        return check

    def above(self, other: str) -> Validator:
        """Validator: the value stays above parameter ``other`` (once that is declared)."""
        def check(value) -> str | None:
            lo = self.values.get(other)
            return None if lo is None or value > lo else f'must stay above {other} = {lo}'
        return check

    def __getitem__(self, name: str) -> Any:
        return self.values[name]

    def add_validator(self, name: str, validate: Validator) -> None:
        self._validators.setdefault(name, []).append(validate)

    def on_change(self, listener: Callable[[dict[str, Any]], None]) -> None:
        """``listener`` gets {name: new value} after every accepted update."""
        self._listeners.append(listener)

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        for p in params:
            for check in self._validators.get(p.name, []):
                reason = check(p.value)
                if reason is not None:
                    msg = f'refused {p.name}={p.value!r}: {reason}'
                    if not self._declaring:
                        self._node.get_logger().error(msg)
                    return SetParametersResult(successful=False, reason=msg)
        return SetParametersResult(successful=True)

    def _after_set(self, params: list[Parameter]) -> None:
        changed = {p.name: p.value for p in params if p.name in self.values}
        self.values.update(changed)
        if changed:
            for listener in self._listeners:
                listener(changed)


def _reason(exc: Exception) -> str:
    text = str(exc)
    return text.split('Reason: ', 1)[1].rsplit(':', 1)[0] if 'Reason: ' in text else text


def _choice_validator(name: str, choices: Sequence[str]) -> Validator:
    allowed = tuple(choices)

    def check(value: Any) -> str | None:
        if value not in allowed:
            return f'unknown {name} {value!r}; valid: {", ".join(allowed)}'
        return None

    return check


def numbers(n: int | None, kind: str = 'finite'):
    """Validator of a list parameter: ``n`` values (any number ≥ 1 when None), all finite,
    and ``positive`` (> 0) or ``non-negative`` (≥ 0) when ``kind`` says so."""
    ok = {'finite': lambda x: True, 'positive': lambda x: x > 0,
          'non-negative': lambda x: x >= 0}[kind]
    what = 'finite' if kind == 'finite' else f'finite {kind}'

    def check(v):
        if (n is not None and len(v) != n) or not v or \
                not all(math.isfinite(x) and ok(x) for x in v):
            return f'needs {n if n is not None else "one or more"} {what} values'
        return None
    return check


def _command_line_values(argv: Sequence[str], node: str) -> dict[str, str]:
    """``-p name:=value`` (and ``-p node:name:=value`` for this node) after ``--ros-args``."""
    found: dict[str, str] = {}
    ros = False
    for k, tok in enumerate(argv):
        if tok == '--ros-args':
            ros = True
        elif tok == '--':
            ros = False
        elif ros and tok in ('-p', '--param') and k + 1 < len(argv) and ':=' in argv[k + 1]:
            key, raw = argv[k + 1].split(':=', 1)
            target, _, pname = key.rpartition(':')
            if not target or target == node:
                found[pname] = raw
    return found


def _wanted(default: Any) -> str:
    if isinstance(default, bool):
        return 'true or false'
    if isinstance(default, int):
        return 'an integer'
    if isinstance(default, float):
        return 'a number'
    if isinstance(default, str):
        return 'a string'
    if isinstance(default, (list, tuple)) and default:
        return {bool: 'a list of true/false values', int: 'a list of integers',
                float: 'a list of numbers', str: 'a list of strings'}.get(type(default[0]),
                                                                          'a list')
    return 'a list'


def _taken_as(value: Any, default: Any) -> tuple[bool, Any]:
    """(fits, value as the parameter takes it): an integer where a double is declared is
    that double (rcl reads ``-p timeout:=5`` as an integer), likewise in a list."""
    def one(v, d) -> tuple[bool, Any]:
        if isinstance(d, bool) or isinstance(v, bool):
            return isinstance(v, bool) and isinstance(d, bool), v
        if isinstance(d, int):
            return isinstance(v, int), v
        if isinstance(d, float):
            return isinstance(v, (int, float)), float(v) if isinstance(v, int) else v
        return isinstance(v, type(d)), v
    if isinstance(default, (list, tuple)):
        if not isinstance(value, (list, tuple)):
            return False, value
        if not default:
            return True, value
        taken = [one(v, default[0]) for v in value]
        return all(ok for ok, _ in taken), [v for _, v in taken]
    return one(value, default)


def _wrong_type_on_the_command_line(name: str, default: Any, node: str) -> str | None:
    """Why a ``-p`` value of ``name`` cannot be its type, or None. rcl drops a command-line
    value of some wrong types silently when a parameter file also sets the parameter
    (``-p magnification:=abc`` then left ×8300 and ``-p width:=256.0`` left 512 without a
    word), so the command line itself is read: the same refusal with or without a file."""
    raw = _command_line_values(sys.argv, node).get(name)
    if raw is None:
        return None
    try:
        given = yaml.safe_load(raw)
    except yaml.YAMLError:
        given = raw
    if isinstance(given, str) and isinstance(default, float):
        with contextlib.suppress(ValueError):
            given = float(given)         # 60e-6: a number to rcl, a string to YAML 1.1
    if _taken_as(given, default)[0]:
        return None
    return f'-p {name}:={raw} is not {_wanted(default)}'


def _override(node: Node, name: str, default: Any) -> str | None:
    """The file's or command line's value of ``name`` as the parameter takes it (an integer
    promoted to the declared double), or why it cannot be taken."""
    overrides = getattr(node, '_parameter_overrides', {})   # rclpy keeps them there
    given = overrides.get(name)
    if given is None:
        return None
    fits, value = _taken_as(given.value, default)
    if not fits:
        return f'{given.value!r} (from a parameter file) is not {_wanted(default)}'
    if value is not given.value:
        overrides[name] = Parameter(name, value=value)
    return None


def check_overrides(node: Node) -> None:
    """StartupError for a parameter given (by a file or ``-p``) that the node does not
    declare: a misspelt name would otherwise run with the default without a word."""
    overrides = getattr(node, '_parameter_overrides', {})
    declared = set(node._parameters)                        # (rclpy's own, too)
    unknown = sorted(n for n in overrides if n not in declared)
    if unknown:
        valid = ', '.join(sorted(declared - {'use_sim_time', 'start_type_description_service'}))
        raise StartupError(f'unknown parameter{"s" if len(unknown) > 1 else ""} '
                           f'{", ".join(unknown)} (from a parameter file or -p); valid: {valid}')
