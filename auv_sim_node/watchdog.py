"""ROS-free guards of auv_sim's command input: the command watchdog and the command source.

Watchdog (real time): after `command_timeout` s of the sim's running time without a valid
stern_plane_cmd the fin goes neutral (0 rad) or holds the last command
(`command_timeout_action`); the next valid command ends it. It is armed by the first valid
command (before it the fin is neutral anyway, and the nodes of a loop start in any order). The
silence is counted in the sim's ticks, each at most `tick_cap_ns` (the real-time schedule's
overrun threshold, 1.5 periods): a stall of the sim itself (SIGSTOP, load), during which the
controller has no sample to answer, is not a timeout. Times are ns, passed in.

Command source: with `command_source` set (a node name), only commands published by that node
are applied. rclpy 7.1 (Jazzy) gives a subscription callback no publisher GID (its MessageInfo
has the timestamps and sequence numbers only; `publisher_gid` came with ros2/rclpy#1466, after
Jazzy), so a command cannot be traced to its publisher. The sim uses the graph instead: a
command is applied only while every publisher on the topic belongs to the source node. While
any other publisher is there, no command can be attributed, and every command is refused as
'foreign_publisher' (the watchdog then takes the fin to its timeout action). A name is not an
identity: any node can take the source's name (DDS Security is what authenticates a node).
"""

from __future__ import annotations

import re
from typing import Sequence

WATCHDOG_ACTIONS = ('hold', 'neutral')
NEUTRAL = 0.0                   # rad, the stern plane's neutral angle
# The graph is asked again when the number of matched publishers changes, and at least this
# often while commands arrive (a publisher replaced by another keeps the count).
SOURCE_REFRESH_NS = 100_000_000
_NODE_NAME = re.compile(r'/?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*')


def timeout_action_refusal(action: object) -> str | None:
    """Why `command_timeout_action` cannot be `action`; None if it is valid."""
    if action in WATCHDOG_ACTIONS:
        return None
    return (f'command_timeout_action = {action!r}: must be one of '
            f'{", ".join(WATCHDOG_ACTIONS)}')


def command_source_refusal(source: str) -> str | None:
    """Why `command_source` cannot be `source`; None if it is '' or a node name."""
    if source == '' or _NODE_NAME.fullmatch(source):
        return None
    return (f'command_source = {source!r}: must be empty (any publisher) or a node name such '
            f'as auv_controller or /vehicle/auv_controller')


def fully_qualified(name: str, namespace: str) -> str:
    """The fully qualified name of node `name` (absolute, or relative to `namespace`)."""
    return name if name.startswith('/') else f'{namespace.rstrip("/")}/{name}'


class CommandWatchdog:
    """The command watchdog (module docstring); `timeout` s, 0 = off."""

    def __init__(self, timeout: float, action: str, tick_cap_ns: int) -> None:
        refusal = timeout_action_refusal(action)
        if refusal is not None:
            raise ValueError(refusal)
        self.timeout = timeout
        self.action = action
        self.tick_cap_ns = tick_cap_ns
        self.fired = False
        self.firings = 0                # how often it has fired
        self.silence_ns = 0             # the sim's running time since the last valid command
        self.last_command_ns: int | None = None

    def configure(self, timeout: float, action: str) -> None:
        """New parameters; switching it off ends a timeout."""
        refusal = timeout_action_refusal(action)
        if refusal is not None:
            raise ValueError(refusal)
        self.timeout, self.action = timeout, action
        if timeout <= 0.0:
            self.fired = False

    def on_command(self, now_ns: int) -> bool:
        """A valid command was applied at `now_ns`; True if it ends a timeout."""
        self.last_command_ns = now_ns
        self.silence_ns = 0
        recovered, self.fired = self.fired, False
        return recovered

    def on_tick(self, elapsed_ns: int) -> bool:
        """A tick `elapsed_ns` after the previous one (counted up to tick_cap_ns); True when
        the timeout fires (once per timeout)."""
        if self.last_command_ns is None:
            return False
        self.silence_ns += min(elapsed_ns, self.tick_cap_ns)
        if self.fired or self.timeout <= 0.0 or self.silence_ns <= self.timeout * 1e9:
            return False
        self.fired = True
        self.firings += 1
        return True

    def seconds_since_command(self, now_ns: int) -> float | None:
        """Wall seconds since the last valid command at `now_ns`; None before the first."""
        if self.last_command_ns is None:
            return None
        return (now_ns - self.last_command_ns) * 1e-9

    def applied(self, held: float) -> float:
        """The angle to apply with `held` the last valid command: neutral while fired with the
        'neutral' action, else `held`."""
        return NEUTRAL if self.fired and self.action == 'neutral' else held


class CommandSource:
    """Which commands may be applied: any (`node` ''), or only while every publisher on the
    command topic is the node `node` (fully qualified); module docstring."""

    def __init__(self, node: str, refresh_ns: int = SOURCE_REFRESH_NS) -> None:
        self.node = node
        self.refresh_ns = refresh_ns
        self.publishers: tuple[str, ...] = ()      # their nodes, as the graph last showed them
        self._matched: int | None = None
        self._asked_ns = 0

    @property
    def restricted(self) -> bool:
        return bool(self.node)

    def stale(self, matched: int, now_ns: int) -> bool:
        """Whether to ask the graph again: the subscription now has `matched` publishers."""
        return matched != self._matched or now_ns - self._asked_ns >= self.refresh_ns

    def update(self, publishers: Sequence[str], matched: int, now_ns: int) -> None:
        """The graph shows publishers of these (fully qualified) nodes; `matched` as in stale."""
        self.publishers = tuple(publishers)
        self._matched = matched
        self._asked_ns = now_ns

    def foreign(self) -> list[str]:
        """The publishers' nodes that are not the source (none if unrestricted)."""
        return [p for p in self.publishers if p != self.node] if self.restricted else []

    def accepts(self) -> bool:
        """A command received now may be applied."""
        return not self.restricted or (bool(self.publishers) and not self.foreign())


def commanders_problem(publishers: Sequence[str]) -> str | None:
    """The error when more than one publisher commands the fin ('2 publishers on
    stern_plane_cmd: /a, /b'); None for one or none."""
    if len(publishers) <= 1:
        return None
    return f'{len(publishers)} publishers on stern_plane_cmd: {", ".join(publishers)}'
