"""ROS messages to and from plain data and YAML, as ``ros2 topic echo`` prints them and
``ros2 topic pub`` reads them (no rclpy: the generated message classes describe themselves).

Types are named as ROS names them: ``sensor_msgs/msg/Range``, ``std_srvs/srv/Trigger`` (the
short ``sensor_msgs/Range`` is taken for messages). ``to_data`` gives nested dicts in field
order, sequences as lists; ``fill`` sets a message's fields from such data, refusing a field
the type does not have.
"""

from __future__ import annotations

import array
import importlib
import re
from typing import Any

import numpy as np
import yaml

__all__ = ['TypeNameError', 'field', 'fill', 'interface', 'to_data', 'to_yaml']

_NESTED = re.compile(r'^(?:sequence<)?([A-Za-z_]\w*)/([A-Za-z_]\w*)(?:, *\d+)?>?(?:\[\d*\])?$')


class TypeNameError(ValueError):
    """A type name that names no installed interface; the message is one line."""


def interface(name: str, kind: str = 'msg'):
    """The class of ``pkg/msg/Name`` (``kind`` msg), ``pkg/srv/Name`` or ``pkg/action/Name``."""
    parts = name.strip('/').split('/')
    if len(parts) == 2 and kind == 'msg':
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or not all(parts):
        raise TypeNameError(f'{name!r} is not a type name like pkg/{kind}/Name')
    pkg, sub, cls = parts
    try:
        module = importlib.import_module(f'{pkg}.{sub}')
        return getattr(module, cls)
    except (ImportError, AttributeError):
        raise TypeNameError(f'no interface {pkg}/{sub}/{cls} is installed') from None


def _nested_class(type_string: str):
    m = _NESTED.match(type_string)
    return interface(f'{m.group(1)}/msg/{m.group(2)}') if m else None


def _plain(value: Any) -> Any:
    if hasattr(value, 'get_fields_and_field_types'):
        return to_data(value)
    if isinstance(value, (array.array, np.ndarray)):
        return [_plain(v) for v in value.tolist()]
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, bytes):
        return list(value)
    if isinstance(value, np.generic):
        return value.item()
    return value


def to_data(msg) -> dict[str, Any]:
    """A message as nested dicts (field order kept), sequences as lists; a single byte
    (``octet``, ``byte``) as its number."""
    out = {}
    for name, kind in msg.get_fields_and_field_types().items():
        value = getattr(msg, name)
        if kind in ('octet', 'byte') and isinstance(value, bytes) and len(value) == 1:
            out[name] = value[0]
        else:
            out[name] = _plain(value)
    return out


def field(data: Any, path: str) -> Any:
    """``header.stamp.sec`` of plain data (``--field``); KeyError names the missing part."""
    for part in [p for p in path.split('.') if p]:
        if isinstance(data, list) and part.isdigit():
            data = data[int(part)]
        elif isinstance(data, dict) and part in data:
            data = data[part]
        else:
            raise KeyError(f'no field {part!r} in {path!r}')
    return data


def to_yaml(data: Any) -> str:
    """YAML in ros2's style: block mappings, flow lists of numbers."""
    class Dumper(yaml.SafeDumper):
        pass

    def listing(dumper, value):
        flow = all(not isinstance(v, (dict, list)) for v in value)
        return dumper.represent_sequence('tag:yaml.org,2002:seq', value, flow_style=flow)
    Dumper.add_representer(list, listing)
    return yaml.dump(data, Dumper=Dumper, sort_keys=False, default_flow_style=False,
                     allow_unicode=True, width=100)


def _real(v: Any) -> Any:
    """A number for a float field: an integer, or a string YAML 1.1 leaves as one (1e-5)."""
    if isinstance(v, bool):
        return v
    if isinstance(v, int):
        return float(v)
    if isinstance(v, str):
        try:
            return float(v)
        except ValueError:
            return v
    return v


def fill(msg, data: dict[str, Any] | None):
    """Set ``msg``'s fields from ``data`` (nested dicts and lists; numbers converted to the
    field's kind); returns ``msg``. ValueError names a field the type does not have."""
    if not data:
        return msg
    if not isinstance(data, dict):
        raise ValueError(f'{type(msg).__name__}: expected a mapping of fields, got {data!r}')
    types = msg.get_fields_and_field_types()
    for name, value in data.items():
        if name not in types:
            raise ValueError(f'{type(msg).__name__} has no field {name!r} (fields: '
                             f'{", ".join(types)})')
        kind = types[name]
        nested = _nested_class(kind)
        if nested is not None:
            if isinstance(value, list):
                setattr(msg, name, [fill(nested(), v) for v in value])
            else:
                fill(getattr(msg, name), value)
            continue
        real = kind.startswith(('double', 'float', 'sequence<double', 'sequence<float'))
        if real:
            value = [_real(v) for v in value] if isinstance(value, list) else _real(value)
        try:
            setattr(msg, name, value)
        except (AssertionError, TypeError, ValueError) as exc:
            raise ValueError(f'{type(msg).__name__}.{name} ({kind}): {value!r} does not fit '
                             f'({exc or "wrong kind"})') from None
    return msg
