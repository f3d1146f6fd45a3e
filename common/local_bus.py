"""In-process delivery between the nodes of one process (a placement, docs/architecture.md).

Nodes that a placement puts in one process share one Zenoh session and one ``LocalBus``.
A publisher hands each message object to the inputs of that process whose key matches,
and puts it on Zenoh for the other processes only (``Locality.REMOTE``): no encoding, no
socket, no Zenoh thread between two nodes of one process. Measured before this existed,
each 1 kHz message between two processes cost ~180 us of CPU on this 2-core machine, about
as much as the cores' own work.

Nodes still declare their keys, tokens and queryables on Zenoh as before, so each can be
moved to a process of its own by changing the placement only. Messages are immutable
once built (their arrays are read-only), so producer and consumers can share the object.
"""

from __future__ import annotations

from typing import Any, Protocol


class LocalInput(Protocol):
    key: str

    def deliver(self, msg: Any) -> None: ...


def key_matches(pattern: str, key: str) -> bool:
    """Zenoh key-expression matching for the patterns the services subscribe with: chunks
    separated by ``/``, ``*`` one chunk, ``**`` any number of chunks (none included)."""
    return _match(pattern.split("/"), key.split("/"))


def _match(pat: list[str], key: list[str]) -> bool:
    if not pat:
        return not key
    head = pat[0]
    if head == "**":
        return any(_match(pat[1:], key[i:]) for i in range(len(key) + 1))
    if not key:
        return False
    if head == "*" or head == key[0]:
        return _match(pat[1:], key[1:])
    return False


class LocalBus:
    """The inputs of one process by key; a publisher asks for its key's subscribers."""

    def __init__(self, alone: bool = False) -> None:
        # alone: no other process takes part (the one-thread loop, deploy/closed_loop.py):
        # publishers hand messages to this process only, never encoded, never on Zenoh
        self.alone = alone
        self._inputs: list[LocalInput] = []
        self._by_key: dict[str, tuple[LocalInput, ...]] = {}

    def register(self, inp: LocalInput) -> None:
        self._inputs.append(inp)
        self._by_key.clear()

    def unregister(self, inp: LocalInput) -> None:
        if inp in self._inputs:
            self._inputs.remove(inp)
            self._by_key.clear()

    def subscribers(self, key: str) -> tuple[LocalInput, ...]:
        """Inputs whose key expression matches ``key`` (cached: keys are few and fixed)."""
        found = self._by_key.get(key)
        if found is None:
            found = self._by_key[key] = tuple(i for i in self._inputs if key_matches(i.key, key))
        return found

    def deliver(self, key: str, msg: Any) -> int:
        subs = self.subscribers(key)
        for inp in subs:
            inp.deliver(msg)
        return len(subs)
