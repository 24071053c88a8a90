"""Microscope backends behind the sem_camera_node: ``sim`` (default) and ``fibsem``."""

from sem_camera_node.backends.base import (
    Acquisition,
    BackendError,
    Capabilities,
    ColumnState,
    SemBackend,
    backend_names,
    create_backend,
)

__all__ = ['Acquisition', 'BackendError', 'Capabilities', 'ColumnState', 'SemBackend',
           'backend_names', 'create_backend']
