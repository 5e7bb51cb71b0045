"""The landing behaviour tree (py_trees): search, approach, descend, pause, abort, reroute, land."""

from __future__ import annotations

from safeland.behavior.tree import LandingTree as LandingTree

__all__ = ["LandingTree"]
