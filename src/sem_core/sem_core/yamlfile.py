"""Writing the project's YAML files (models, camera calibrations): a commented header, then
the document with its keys in the given order."""

from __future__ import annotations

from pathlib import Path

import yaml

__all__ = ['write_yaml']


def write_yaml(path: str | Path, doc: dict, header: str = '', flow: bool = False) -> None:
    """``header`` lines become ``#`` comments; ``flow`` writes inner lists and mappings on
    one line each (the model files' joint rows)."""
    text = yaml.safe_dump(doc, sort_keys=False, default_flow_style=None if flow else False,
                          width=1000 if flow else 80)
    lines = [f'# {ln}' if ln else '#' for ln in header.splitlines()]
    Path(path).write_text('\n'.join([*lines, text]) if lines else text)
