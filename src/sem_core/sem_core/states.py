"""A node's state as a word, the way its status message says it (ROS-free).

Each node's status message is one of its state words, or ``word: detail`` where the state
carries a reason or an outcome (``failed: the instrument did not apply …``, ``acquired: 50
of 50 configurations``). A node keeps the state as a member of a ``JobState`` enumeration
and the detail beside it; a client reading another node's status parses the message back
into that node's enumeration (an unknown word is None, not a guess).
"""

from __future__ import annotations

from enum import Enum
from typing import TypeVar

__all__ = ['JobState']

S = TypeVar('S', bound='JobState')


class JobState(Enum):
    """Base of the nodes' state enumerations (members: the word as the value)."""

    def message(self, detail: str = '') -> str:
        """The status message: the word, and the detail after a colon when there is one."""
        return f'{self.value}: {detail}' if detail else self.value

    @classmethod
    def parse(cls: type[S], message: str) -> tuple[S | None, str]:
        """(state, detail) of a status message; state None for a word not of ``cls``."""
        word, _, detail = message.partition(':')
        try:
            return cls(word.strip()), detail.strip()
        except ValueError:
            return None, message
