"""Bounded memo tables for pure functions of exact inputs (decoded payloads, assignments,
candidate fits): robots of one process that ask the same question share one answer."""

from __future__ import annotations

from itertools import islice
from typing import TypeVar

V = TypeVar("V")


def remember(table: dict, key: object, value: V, limit: int) -> V:
    """Store ``value`` under ``key``, first dropping the oldest quarter of the entries once
    ``table`` holds ``limit`` (insertion order: the oldest question is the one least likely
    asked again).  A quarter at a time: finding a dict's oldest entry walks past the slots
    of those deleted before it, so dropping one per call cost a walk of hundreds of slots
    each time (one per broadcast in a large run)."""
    if len(table) >= limit:
        for old in list(islice(table, max(1, limit // 4))):
            del table[old]
    table[key] = value
    return value
