"""Campaigns: many seeded trials on local worker processes or a Ray cluster, and their aggregate.

The trial list is a pure function of the campaign seed (`plan_trials`), every trial is a pure
function of its spec and the configuration (`run_spec`), so two executors give the same results
for the same seeds and only `wall_s` differs.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from safeland.core.config import SafelandConfig, config_from_dict
from safeland.core.errors import InvalidInputError, SafelandError
from safeland.sim.world import SCENES

__all__ = [
    "TrialSpec",
    "aggregate",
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
    from safeland.sim.trial import TrialResult

    res = TrialResult(
        seed=spec.seed,
        scene=spec.scene,
        people=spec.people,
        segmenter=spec.segmenter,
        perception_hz=spec.perception_hz,
        altitude_m=spec.altitude_m,
        outcome="error",
        success=False,
        time_to_land_s=None,
        sim_time_s=0.0,
        frames=0,
    )
    out = res.to_json()
    out["error"] = f"{type(err).__name__}: {err}"
    return out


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


def _quantile(values: Sequence[float], q: float) -> float | None:
    if not values:
        return None
    return round(float(np.quantile(np.asarray(values, dtype=np.float64), q)), 4)


def aggregate(trials: Sequence[dict[str, Any]], *, wall_s: float) -> dict[str, Any]:
    """The campaign's aggregate (the RESULTS.json `aggregate` object)."""
    n = len(trials)
    lat = [float(v) for t in trials for v in t["latencies_s"]]
    lat_in = [float(v) for t in trials for v in t.get("latencies_entered_s", [])]
    ttl = [float(t["time_to_land_s"]) for t in trials if t["time_to_land_s"] is not None]
    outcomes: dict[str, int] = {}
    for t in trials:
        outcomes[t["outcome"]] = outcomes.get(t["outcome"], 0) + 1
    stage_keys = sorted({k for t in trials for k in t.get("timings_ms", {})})
    stages = {
        k: round(float(np.mean([t["timings_ms"][k] for t in trials if k in t["timings_ms"]])), 3)
        for k in stage_keys
    }
    interventions = [iv for t in trials for iv in t["interventions"]]
    return {
        "trials": n,
        "success_rate": round(sum(1 for t in trials if t["success"]) / n, 6) if n else 0.0,
        "successes": sum(1 for t in trials if t["success"]),
        "outcomes": outcomes,
        "errors": sum(1 for t in trials if t["outcome"] == "error"),
        "unsafe_landings": sum(1 for t in trials if t["unsafe_landing"]),
        "false_negatives": sum(int(t["false_negatives"]) for t in trials),
        "false_negatives_unobserved": sum(int(t["false_negatives_unobserved"]) for t in trials),
        "false_positive_interventions": sum(int(t["false_positive_interventions"]) for t in trials),
        "preempted_interventions": sum(int(t.get("preempted_interventions", 0)) for t in trials),
        "interventions": len(interventions),
        "interventions_by_cause": {
            c: sum(1 for iv in interventions if iv["cause"] == c)
            for c in sorted({iv["cause"] for iv in interventions})
        },
        "intrusions": sum(len(t["intrusions"]) for t in trials),
        "late_intrusions": sum(int(t["late_intrusions"]) for t in trials),
        "response_latency_s": {
            "n": len(lat),
            "p50": _quantile(lat, 0.5),
            "p95": _quantile(lat, 0.95),
            "max": round(max(lat), 4) if lat else None,
        },
        "response_latency_entered_s": {
            "n": len(lat_in),
            "p50": _quantile(lat_in, 0.5),
            "p95": _quantile(lat_in, 0.95),
            "max": round(max(lat_in), 4) if lat_in else None,
        },
        "preempted_intrusions": sum(int(t.get("preempted_intrusions", 0)) for t in trials),
        "time_to_land_s": {"p50": _quantile(ttl, 0.5), "p95": _quantile(ttl, 0.95)},
        "cpu_s": round(sum(float(t.get("cpu_s", 0.0)) for t in trials), 3),
        "sim_time_s": round(sum(float(t["sim_time_s"]) for t in trials), 3),
        "frames": sum(int(t["frames"]) for t in trials),
        "stage_ms_mean": stages,
        "wall_s": round(wall_s, 3),
    }


def _progress(total: int, enabled: bool) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, desc="trials", unit="trial", disable=not enabled, leave=True)


def _run_local(
    specs: Sequence[TrialSpec],
    cfg: dict[str, Any],
    workers: int,
    tick: Callable[[dict[str, Any]], None],
) -> list[dict[str, Any]]:
    if workers <= 1:
        out = []
        for s in specs:
            out.append(run_spec(s, cfg))
            tick(out[-1])
        return out
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    results: list[dict[str, Any] | None] = [None] * len(specs)
    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init) as ex:
        futs = {ex.submit(run_spec, s, cfg): i for i, s in enumerate(specs)}
        for fut in as_completed(futs):
            results[futs[fut]] = r = fut.result()
            tick(r)
    return [r for r in results if r is not None]


def _run_ray(
    specs: Sequence[TrialSpec],
    cfg: dict[str, Any],
    tick: Callable[[dict[str, Any]], None],
    *,
    address: str | None,
    workers: int | None,
) -> list[dict[str, Any]]:
    try:
        import ray
    except ImportError as err:
        raise SafelandError(
            "campaign: --executor ray needs Ray: pip install 'safeland[ray]' (or 'ray>=2.9')"
        ) from err
    started = False
    if not ray.is_initialized():
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if address:
            kwargs["address"] = address
        elif workers:
            kwargs["num_cpus"] = workers
        ray.init(**kwargs)
        started = True
    try:
        remote = ray.remote(num_cpus=1)(_ray_trial)
        refs = [remote.remote(s, cfg) for s in specs]
        index = {r: i for i, r in enumerate(refs)}
        results: list[dict[str, Any] | None] = [None] * len(specs)
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for r in done:
                results[index[r]] = res = ray.get(r)
                tick(res)
        return [r for r in results if r is not None]
    finally:
        if started:
            ray.shutdown()


def _ray_trial(spec: TrialSpec, cfg: dict[str, Any]) -> dict[str, Any]:
    _worker_init()
    return run_spec(spec, cfg)


def run_campaign(
    specs: Iterable[TrialSpec],
    config: SafelandConfig | None = None,
    *,
    workers: int | None = None,
    executor: str = "local",
    ray_address: str | None = None,
    progress: bool = True,
    on_result: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Run the trials; returns `{"aggregate": ..., "trials": [...]}` in spec order.

    Args:
        workers: local worker processes (default: CPU count); with Ray, CPUs of a local cluster.
        executor: "local" or "ray" (starts a local Ray, or joins `ray_address` / RAY_ADDRESS).
        on_result: called with each trial's result as it completes (e.g. to append to a log).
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

    def tick(result: dict[str, Any]) -> None:
        bar.update(1)
        if on_result is not None:
            on_result(result)

    try:
        if executor == "local":
            trials = _run_local(spec_list, cfg, min(n_workers, len(spec_list)), tick)
        else:
            trials = _run_ray(
                spec_list,
                cfg,
                tick,
                address=ray_address or os.environ.get("RAY_ADDRESS"),
                workers=workers,
            )
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    agg = aggregate(trials, wall_s=wall)
    agg["executor"] = executor
    agg["workers"] = n_workers
    agg["cpu_count"] = os.cpu_count()
    with contextlib.suppress(OSError):
        agg["load_avg_1m"] = round(os.getloadavg()[0], 2)
    if trials:
        agg["segmenter"] = trials[0]["segmenter"]
        agg["perception_hz"] = trials[0]["perception_hz"]
        agg["altitude_m"] = trials[0]["altitude_m"]
    agg["trial_wall_s_mean"] = (
        round(float(np.mean([t["wall_s"] for t in trials])), 3) if trials else math.nan
    )
    return {"aggregate": agg, "trials": trials}
