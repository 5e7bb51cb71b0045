"""The closed-loop simulator: procedural worlds, rendering, people, a kinematic vehicle, trials."""

from __future__ import annotations

__all__: list[str] = []
