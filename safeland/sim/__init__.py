"""The closed-loop simulator: procedural worlds, rendering, people, a kinematic vehicle, trials.

The only package that knows the simulator. Importing it plugs the simulator's parts into the
layers below: the `noisy` segmentation backend, the `sim:` camera URI scheme and the MAVLink
decoding of the simulated vehicle's truth messages.
"""

from __future__ import annotations

from safeland.sim import plugins as _plugins

_plugins.register()

__all__: list[str] = []
