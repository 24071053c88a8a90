"""What the calibration's procedures ask of their node (ROS-free): one ``Step`` type.

The acquisition (``PointLinkAcquisition.procedure``) and the open-loop validation
(``validation.open_loop_validation``) are generators of ``Step``s; the node carries each out
over its timer's ticks, never blocking, and sends back the result (``None`` unless a kind
below says otherwise). A procedure that cannot go on raises ``ProcedureFailed``.

Kinds, and what the node does:

- ``poll``: one tick; sends back ``(t, q)``, ROS time [s] and the measured joints.
- ``trajectory`` (value: list of (time [s], joints)): sent to the robot (the servo is off).
- ``servo`` (value: on or off): the visual servo enabled or paused.
- ``depth_axis`` (value: driven or held): the servo's depth axis.
- ``track`` (value: on or off): autofocus tracking.
- ``recorded`` (value: joints): a configuration of the data set, written and published.
- ``skipped`` (value: the reason): a configuration left out, logged.
- ``prepare`` (value: take a new reference): tracking on and settled, the servo's reference
  (when asked, when it has none or when it has lost the object), the object centred.
- ``move_to`` (value: revolute angles [rad], model, leg [rad], speed [rad/s]): the revolute
  joints moved there by the acquisition's legs and re-centring (``procedure(moves_only)``).
- ``ensure_reference``: a new servo reference when the object was lost.
- ``recentre``: the servo converged on its reference again.
- ``wait_depths`` (value: how many): that many autofocus depths seen.
- ``take_up_play`` (value: the model of the run): sends back the joints the run starts from.
- ``run`` (value: name, trajectory): one open-loop run measured; sends back its
  ``ValidationRun``.

``what`` says what the step is for, in the node's messages.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ['ProcedureFailed', 'Step']


class ProcedureFailed(Exception):
    """The procedure cannot go on; the message says why."""


@dataclass
class Step:
    """One thing a procedure asks its node to carry out (the kinds: the module's text)."""

    kind: str
    value: Any = None
    what: str = ''
