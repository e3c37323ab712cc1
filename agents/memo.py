"""Bounded memo tables for pure functions of exact inputs (decoded payloads, assignments,
candidate fits): robots of one process that ask the same question share one answer."""

from __future__ import annotations

from typing import TypeVar

V = TypeVar("V")


def remember(table: dict, key: object, value: V, limit: int) -> V:
    """Store ``value`` under ``key``, first dropping the oldest entry once ``table`` holds
    ``limit`` (insertion order: the oldest question is the one least likely asked again)."""
    if len(table) >= limit:
        del table[next(iter(table))]
    table[key] = value
    return value
