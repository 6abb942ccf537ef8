"""The node layer's exceptions."""

from __future__ import annotations


class StartupError(Exception):
    """A node cannot start (bad parameter from a file or the command line): one line, exit 2."""


class CallError(RuntimeError):
    """A service call failed: no answer in time, refused, or an answer off the contract."""


class Interrupted(Exception):
    """The caller's stop event was set while it waited."""


class LearnerError(RuntimeError):
    """A trial over the graph failed (undecided, timed out, off the contract)."""


class Unrepeatable(LearnerError):
    """An error that trying again would only repeat."""


class ReplayError(RuntimeError):
    """A bag cannot be replayed or verified; the message says why."""


class NodeVanished(CallError):
    """The driver or the controller vanished (its liveliness lapsed): the message names it."""


class GraphClash(Unrepeatable):
    """Another graph (a node with one of our names, a second command publisher) shares this
    graph's domain and namespace: the message names it and how to pick another."""
