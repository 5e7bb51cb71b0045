"""Campaigns: many seeded trials on local worker processes or a Ray cluster, and their aggregate.

The trial list is a pure function of the campaign seed (`plan_trials`), every trial is a pure
function of its spec and the configuration (`run_spec`), so two executors give the same results
for the same seeds and only `wall_s` differs. Each trial comes back as a
`safeland.analysis.results.TrialRecord` and the aggregate is `aggregate_trials` of them, the same
function `safeland report RESULTS.json` uses.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from safeland.analysis.ray_jobs import run_on_ray
from safeland.analysis.results import CampaignResults, RunInfo, TrialRecord
from safeland.core.config import SafelandConfig, config_from_dict
from safeland.core.errors import InvalidInputError
from safeland.sim.world import SCENES

__all__ = [
    "TrialSpec",
    "parse_people",
    "plan_trials",
    "run_campaign",
    "run_spec",
]


@dataclass(frozen=True, slots=True)
class TrialSpec:
    """Everything that defines one trial besides the configuration."""

    seed: int
    scene: str
    people: int
    segmenter: str = "truth"
    perception_hz: float = 10.0
    altitude_m: float = 50.0


def parse_people(text: str) -> tuple[int, int]:
    """'1-10' -> (1, 10); '5' -> (5, 5).

    Raises:
        InvalidInputError: not a count or range of counts in 0..50.
    """
    parts = text.strip().split("-")
    try:
        if len(parts) == 1:
            lo = hi = int(parts[0])
        elif len(parts) == 2:
            lo, hi = int(parts[0]), int(parts[1])
        else:
            raise ValueError(text)
    except ValueError:
        raise InvalidInputError(f"--people: expected N or LO-HI, got {text!r}") from None
    if not (0 <= lo <= hi <= 50):
        raise InvalidInputError(f"--people: need 0 <= LO <= HI <= 50, got {text!r}")
    return lo, hi


def plan_trials(
    n: int,
    *,
    seed: int = 0,
    people: tuple[int, int] = (1, 10),
    scenes: Sequence[str] = SCENES,
    segmenter: str = "truth",
    perception_hz: float = 10.0,
    altitude_m: float = 50.0,
) -> list[TrialSpec]:
    """The campaign's trials: scenes in turn, people counts drawn from the campaign seed."""
    if n < 1:
        raise InvalidInputError(f"--trials: must be >= 1, got {n}")
    for s in scenes:
        if s not in SCENES:
            raise InvalidInputError(f"--scene: unknown scene {s!r}; expected one of {SCENES}")
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0xCA])
    counts = rng.integers(people[0], people[1] + 1, size=n)
    return [
        TrialSpec(
            seed=int(seed) * 100_000 + i,
            scene=scenes[i % len(scenes)],
            people=int(counts[i]),
            segmenter=segmenter,
            perception_hz=float(perception_hz),
            altitude_m=float(altitude_m),
        )
        for i in range(n)
    ]


def _config_dict(config: SafelandConfig) -> dict[str, Any]:
    return dataclasses.asdict(config)


def run_spec(spec: TrialSpec, config: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run one trial in this process; a JSON-able result (module level: workers pickle it)."""
    from safeland.sim.trial import run_trial

    cfg = config_from_dict(config) if config else SafelandConfig()
    try:
        res = run_trial(
            cfg,
            seed=spec.seed,
            scene=spec.scene,
            people=spec.people,
            segmenter=spec.segmenter,
            altitude_m=spec.altitude_m,
            perception_hz=spec.perception_hz,
        )
    except Exception as err:  # one broken trial must not lose the campaign
        return _error_result(spec, err)
    return res.to_json()


def _error_result(spec: TrialSpec, err: BaseException) -> dict[str, Any]:
    """A trial that raised: recorded as outcome "error" with the message."""
    return TrialRecord(
        seed=spec.seed,
        outcome="error",
        success=False,
        scene=spec.scene,
        people=spec.people,
        segmenter=spec.segmenter,
        perception_hz=spec.perception_hz,
        altitude_m=spec.altitude_m,
        error=f"{type(err).__name__}: {err}",
    ).to_json()


def _worker_init() -> None:
    """One thread per worker process: the campaign parallelises over trials."""
    try:
        import cv2

        cv2.setNumThreads(1)
    except Exception:  # pragma: no cover
        pass
    try:
        import numba

        numba.set_num_threads(1)
    except Exception:  # pragma: no cover - numba is optional
        pass


def _progress(total: int, enabled: bool) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, desc="trials", unit="trial", disable=not enabled, leave=True)


#: receives one trial's stored result (a dict from a worker) and returns its checked record
_Receive = Callable[[TrialSpec, dict[str, Any]], TrialRecord]


def _run_local(
    specs: Sequence[TrialSpec],
    cfg: dict[str, Any],
    workers: int,
    receive: _Receive,
) -> list[TrialRecord]:
    if workers <= 1:
        return [receive(s, run_spec(s, cfg)) for s in specs]
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    results: list[TrialRecord | None] = [None] * len(specs)
    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init) as ex:
        futs = {ex.submit(run_spec, s, cfg): i for i, s in enumerate(specs)}
        for fut in as_completed(futs):
            i = futs[fut]
            results[i] = receive(specs[i], fut.result())
    return [r for r in results if r is not None]


def _run_ray(
    specs: Sequence[TrialSpec],
    cfg: dict[str, Any],
    receive: _Receive,
    *,
    address: str | None,
    workers: int | None,
) -> list[TrialRecord]:
    results: list[TrialRecord | None] = [None] * len(specs)

    def done(i: int, result: dict[str, Any]) -> None:
        results[i] = receive(specs[i], result)

    run_on_ray(
        _ray_trial,
        [(s, cfg) for s in specs],
        done,
        command="campaign",
        address=address,
        num_cpus=workers,
    )
    return [r for r in results if r is not None]


def _ray_trial(spec: TrialSpec, cfg: dict[str, Any]) -> dict[str, Any]:
    _worker_init()
    return run_spec(spec, cfg)


def _load_avg_1m() -> float | None:
    with contextlib.suppress(OSError):
        return round(os.getloadavg()[0], 2)
    return None


def run_campaign(
    specs: Iterable[TrialSpec],
    config: SafelandConfig | None = None,
    *,
    workers: int | None = None,
    executor: str = "local",
    ray_address: str | None = None,
    progress: bool = True,
    on_result: Callable[[TrialRecord], None] | None = None,
) -> CampaignResults:
    """Run the trials; their records in spec order and the aggregate (`aggregate_trials`).

    Args:
        workers: local worker processes (default: CPU count); with Ray, CPUs of a local cluster.
        executor: "local" or "ray" (starts a local Ray, or joins `ray_address` / RAY_ADDRESS).
        on_result: called with each trial's record as it completes (e.g. to append to a log).

    Raises:
        InvalidInputError: a bad executor or worker count, or a trial whose result does not
            read back as a `TrialRecord` (a bug in the trial, named by its seed).
    """
    spec_list = list(specs)
    cfg = _config_dict(config or SafelandConfig())
    if executor not in ("local", "ray"):
        raise InvalidInputError(f"--executor: expected local or ray, got {executor!r}")
    n_workers = workers if workers is not None else (os.cpu_count() or 1)
    if n_workers < 1:
        raise InvalidInputError(f"--workers: must be >= 1, got {n_workers}")
    t0 = time.perf_counter()
    bar = _progress(len(spec_list), progress)

    def receive(spec: TrialSpec, result: dict[str, Any]) -> TrialRecord:
        record = TrialRecord.from_json(result, f"trial (seed {spec.seed})")
        bar.update(1)
        if on_result is not None:
            on_result(record)
        return record

    try:
        if executor == "local":
            trials = _run_local(spec_list, cfg, min(n_workers, len(spec_list)), receive)
        else:
            trials = _run_ray(
                spec_list,
                cfg,
                receive,
                address=ray_address or os.environ.get("RAY_ADDRESS"),
                workers=workers,
            )
    finally:
        bar.close()
    run = RunInfo(
        wall_s=time.perf_counter() - t0,
        executor=executor,
        workers=n_workers,
        cpu_count=os.cpu_count(),
        load_avg_1m=_load_avg_1m(),
    )
    return CampaignResults.of(trials, run=run)
