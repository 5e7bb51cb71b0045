"""Many independent jobs on Ray: a local cluster started for the call, or one joined by address.

Campaigns (`safeland campaign --executor ray`) and the fleet report (`safeland report DIR
--executor ray`) both hand their jobs here; results come back as they finish, by job index.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from safeland.core.errors import SafelandError


def run_on_ray(
    job: Callable[..., Any],
    jobs_args: Sequence[tuple[Any, ...]],
    done: Callable[[int, Any], None],
    *,
    command: str,
    address: str | None,
    num_cpus: int | None = None,
) -> None:
    """Run `job(*args)` for every args tuple, one CPU each; `done(i, result)` as each finishes.

    A cluster is started for the call (with `num_cpus` CPUs, default all) and shut down after it,
    unless one is running already or `address` names one to join.

    Raises:
        SafelandError: Ray is not installed (one line naming `command` and the extra to install).
    """
    try:
        import ray
    except ImportError as err:
        raise SafelandError(
            f"{command}: --executor ray needs Ray: pip install 'safeland[ray]' (or 'ray>=2.9')"
        ) from err
    started = False
    if not ray.is_initialized():
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if address:
            kwargs["address"] = address
        elif num_cpus:
            kwargs["num_cpus"] = num_cpus
        ray.init(**kwargs)
        started = True
    try:
        remote = ray.remote(num_cpus=1)(job)
        refs = [remote.remote(*args) for args in jobs_args]
        index = {r: i for i, r in enumerate(refs)}
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for r in ready:
                done(index[r], ray.get(r))
    finally:
        if started:
            ray.shutdown()
