"""The landing behaviour tree (py_trees): search, approach, descend, pause, abort, reroute, land.

`tree` builds it (`build_tree`: the whole tree in one place) and wraps it (`LandingTree`);
`leaves` holds the behaviours, `state` the blackboard's keys and records, `choice` the spot choice.
"""

from __future__ import annotations

from safeland.behavior.tree import LandingTree as LandingTree

__all__ = ["LandingTree"]
