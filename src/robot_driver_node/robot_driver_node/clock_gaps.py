"""A gap of ROS time between two control ticks: a stall of this process, to be caught up step
by step, or a jump of the clock, to be skipped (ROS-free).

A gap is a jump when it is longer than ``jump`` s and longer than the fastest clock
(``max_rate`` × real time) could have run in the wall time since the last tick at which ROS
time had moved. After a pause of the process itself (a wall gap between ticks over
``pause`` s: starved, SIGSTOP) that wall time is counted from the pause's start for
``settle`` s more: the control timer runs in its own thread and wakes before the node has
taken the /clock backlog, which may come in several messages, so a tick just after the pause
can see ROS time move a little and the next one the whole stall, 1 ms later.
"""

from __future__ import annotations

__all__ = ['ClockGaps']


class ClockGaps:
    def __init__(self, jump: float, max_rate: float, pause: float = 0.1, settle: float = 1.0):
        self.jump, self.max_rate, self.pause, self.settle = jump, max_rate, pause, settle
        self.wall_moved: float | None = None   # the last tick at which ROS time had moved
        self.wall_tick: float | None = None    # the last tick
        self.paused: tuple[float, float] | None = None   # (wall start, end) of the last pause

    def tick(self, wall: float) -> float:
        """Every tick, first; the wall time since the tick before (0 at the first)."""
        since = 0.0 if self.wall_tick is None else wall - self.wall_tick
        if since > self.pause:
            self.paused = (wall - since, wall)
        self.wall_tick = wall
        return since

    def moved(self, wall: float) -> None:
        """A tick at which ROS time had moved on (a control step is due)."""
        self.wall_moved = wall

    def wall_since(self, wall: float) -> float:
        """The wall time a gap of ROS time seen now has had to pass in."""
        ref = self.wall_moved if self.wall_moved is not None else wall
        if self.paused is not None and wall - self.paused[1] < self.settle:
            ref = min(ref, self.paused[0])
        return wall - ref

    def is_jump(self, gap: float, wall: float) -> bool:
        """``gap`` of ROS time since the step due: a jump of the clock (True), or a stall to
        catch up or an ordinary tick (False)."""
        if -self.jump <= gap <= self.jump:
            return False
        return gap < 0 or gap > self.max_rate * self.wall_since(wall)
