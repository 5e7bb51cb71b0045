"""Campaign records: a trial's scored result, the campaign aggregate, RESULTS.json read and written.

Defined here, below `safeland.sim`, so that `safeland report RESULTS.json` reads what
`safeland campaign` writes without the simulator. `aggregate_trials` is the one aggregation: the
campaign calls it on its trials, the report on the trials it reads back, so both give the same
figures. Scoring (docs/method.md §7, decided): a pre-empted intrusion is listed with
latency 0; a late intrusion (after the commit at the landing altitude) is reported apart and its
trial counts as landed in `success_rate` but not in `success_rate_strict`; an unsafe landing is
always a failure.

RESULTS.json: `{"aggregate": CampaignAggregate.to_json(), "trials": [TrialRecord.to_json(), ...]}`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from safeland.core.errors import InvalidInputError

__all__ = [
    "CampaignAggregate",
    "CampaignResults",
    "FlaggedTrial",
    "InterventionRecord",
    "IntrusionRecord",
    "LatencyStats",
    "RunInfo",
    "TrialRecord",
    "aggregate_trials",
    "load_results",
]

#: outcomes that older RESULTS.json files (and other tools) use for a safe landing
_SUCCESS_OUTCOMES = ("landed", "success", "safe_landing", "ok")
#: the outcome of a trial that touched down beside a person who walked in after the commit
LATE_OUTCOME = "late_intrusion"
_UNSAFE_OUTCOMES = ("unsafe", "unsafe_landing")
_REQUIRED: Any = object()


# -- validation ------------------------------------------------------------------------------
def _bad(where: str, expected: str, value: Any) -> InvalidInputError:
    shown = repr(value)
    if len(shown) > 40:
        shown = shown[:37] + "..."
    return InvalidInputError(f"{where}: expected {expected}, got {shown}")


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


class _Fields:
    """Typed reads from one JSON object; a bad value raises one line naming its place."""

    def __init__(self, data: Any, where: str) -> None:
        if not isinstance(data, dict):
            raise _bad(where, "an object", data)
        self.data: dict[str, Any] = data
        self.where = where

    def _get(self, key: str, default: Any) -> Any:
        if key in self.data:
            return self.data[key]
        if default is _REQUIRED:
            raise InvalidInputError(f"{self.where}: missing {key!r}")
        return default

    def at(self, key: str) -> str:
        return f"{self.where}.{key}"

    def integer(self, key: str, default: Any = _REQUIRED) -> int:
        v = self._get(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise _bad(self.at(key), "an integer", v)
        return v

    def count(self, key: str) -> int:
        v = self.integer(key, 0)
        if v < 0:
            raise _bad(self.at(key), "a count >= 0", v)
        return v

    def number(self, key: str, default: Any = _REQUIRED) -> float:
        v = self._get(key, default)
        if not _is_num(v):
            raise _bad(self.at(key), "a finite number", v)
        return float(v)

    def opt_number(self, key: str) -> float | None:
        return None if self.data.get(key) is None else self.number(key)

    def text(self, key: str, default: Any = _REQUIRED) -> str:
        v = self._get(key, default)
        if not isinstance(v, str):
            raise _bad(self.at(key), "a string", v)
        return v

    def opt_text(self, key: str) -> str | None:
        return None if self.data.get(key) is None else self.text(key)

    def flag(self, key: str, default: Any = _REQUIRED) -> bool:
        v = self._get(key, default)
        if not isinstance(v, bool):
            raise _bad(self.at(key), "true or false", v)
        return v

    def items(self, key: str) -> list[Any]:
        v = self._get(key, [])
        if not isinstance(v, list):
            raise _bad(self.at(key), "a list", v)
        return v

    def numbers(self, key: str) -> tuple[float, ...]:
        items = self.items(key)
        for i, v in enumerate(items):
            if not _is_num(v):
                raise _bad(f"{self.at(key)}[{i}]", "a finite number", v)
        return tuple(float(v) for v in items)

    def number_map(self, key: str) -> dict[str, float]:
        v = self._get(key, {})
        if not isinstance(v, dict):
            raise _bad(self.at(key), "an object", v)
        for k, x in v.items():
            if not _is_num(x):
                raise _bad(f"{self.at(key)}.{k}", "a finite number", x)
        return {k: float(x) for k, x in v.items()}

    def opt_object(self, key: str) -> dict[str, Any] | None:
        v = self.data.get(key)
        if v is not None and not isinstance(v, dict):
            raise _bad(self.at(key), "an object or null", v)
        return v


# -- the nested records ----------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class InterventionRecord:
    """One safety intervention of a trial (`trials[i].interventions[j]`).

    Attributes:
        t_s: simulated time of the pause / abort, seconds.
        kind: "pause" or "abort".
        reason: the tree's reason.
        cause: the truth monitor's verdict: person, guard, false_positive, ground or unknown.
        agl_m: height above ground then, metres (None if not recorded).
        raw: the object as stored, written back unchanged (keys this module does not read kept).
    """

    t_s: float
    kind: str
    reason: str
    cause: str
    agl_m: float | None
    raw: Mapping[str, Any] = field(repr=False, compare=False)

    @classmethod
    def from_json(cls, data: Any, where: str) -> InterventionRecord:
        """Read one stored intervention (InvalidInputError names the bad field)."""
        f = _Fields(data, where)
        return cls(
            t_s=f.number("t_s", 0.0),
            kind=f.text("kind", ""),
            reason=f.text("reason", ""),
            cause=f.text("cause", "unknown"),
            agl_m=f.opt_number("agl_m"),
            raw=dict(f.data),
        )

    def to_json(self) -> dict[str, Any]:
        """The stored object."""
        return dict(self.raw)


@dataclass(frozen=True, slots=True)
class IntrusionRecord:
    """One truth intrusion of a trial (`trials[i].intrusions[j]`).

    Attributes:
        person: index of the person in the trial's crowd.
        t_enter_s: when the person's centre came within r_safe of the spot, seconds.
        phase: the tree's phase then ("left" for a zone the drone had already left).
        agl_m: height above ground then, metres.
        late: it began after the commit at the landing altitude (a late intrusion).
        preempted: the intervention came before the person's centre crossed r_safe (latency 0).
        latency_s: intervention time minus the observable entry (None: no intervention timed).
        raw: the object as stored, written back unchanged.
    """

    person: int
    t_enter_s: float
    phase: str
    agl_m: float | None
    late: bool
    preempted: bool
    latency_s: float | None
    raw: Mapping[str, Any] = field(repr=False, compare=False)

    @classmethod
    def from_json(cls, data: Any, where: str) -> IntrusionRecord:
        """Read one stored intrusion (InvalidInputError names the bad field)."""
        f = _Fields(data, where)
        pre_key = "pre_empted" if "pre_empted" in f.data else "preempted"
        return cls(
            person=f.integer("person", -1),
            t_enter_s=f.number("t_enter_s", 0.0),
            phase=f.text("phase", ""),
            agl_m=f.opt_number("agl_m"),
            late=f.flag("late", False),
            preempted=f.flag(pre_key, False),
            latency_s=f.opt_number("latency_s"),
            raw=dict(f.data),
        )

    def to_json(self) -> dict[str, Any]:
        """The stored object."""
        return dict(self.raw)


# -- a trial ---------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class TrialRecord:
    """A trial's scored result as the campaign stores it (RESULTS.json `trials[i]`).

    The fields mirror `safeland.sim.trial.TrialResult.to_json()`; `from_json` also reads older
    files, which lack some of them (defaults below). Times in seconds of simulated time unless
    named `wall_s` / `cpu_s`.

    Attributes:
        seed: the trial's seed (world, people, noise).
        outcome: landed | unsafe | late_intrusion | timeout | error.
        success: the trial's own verdict, a clean landing (late intrusions are not).
        unsafe_landing: touchdown with a person in the zone since before the commit, or on
            unsafe ground: always a failure.
        latencies_s: response latency of every intrusion with an intervention (pre-empted: 0).
        latencies_entered_s: the same for intrusions whose person entered first (None: a file
            from before they were told apart; then every latency counts as entered).
        extra: keys this module does not know, written back unchanged.
    """

    seed: int
    outcome: str
    success: bool
    scene: str = ""
    people: int = 0
    segmenter: str = ""
    perception_hz: float | None = None
    altitude_m: float | None = None
    time_to_land_s: float | None = None
    sim_time_s: float = 0.0
    frames: int = 0
    interventions: tuple[InterventionRecord, ...] = ()
    latencies_s: tuple[float, ...] = ()
    latencies_entered_s: tuple[float, ...] | None = None
    preempted_intrusions: int = 0
    intrusions: tuple[IntrusionRecord, ...] = ()
    false_negatives: int = 0
    false_negatives_unobserved: int = 0
    false_positive_interventions: int = 0
    preempted_interventions: int = 0
    late_intrusions: int = 0
    unsafe_landing: bool = False
    landing: Mapping[str, Any] | None = None
    phases_s: Mapping[str, float] = field(default_factory=dict)
    timings_ms: Mapping[str, float] = field(default_factory=dict)
    wall_s: float = 0.0
    cpu_s: float = 0.0
    #: the exception of a trial that raised (outcome "error")
    error: str | None = None
    extra: Mapping[str, Any] = field(default_factory=dict, repr=False)

    @classmethod
    def from_json(cls, data: Any, where: str = "trial") -> TrialRecord:
        """Read and check one stored trial.

        Raises:
            InvalidInputError: not an object, no seed or outcome, or a field of the wrong type
                (one line naming it, e.g. `trials[3].latencies_s[0]: expected a finite number`).
        """
        f = _Fields(data, where)
        outcome = f.text("outcome")
        known = set(cls.__dataclass_fields__) - {"extra"}
        return cls(
            seed=f.integer("seed"),
            outcome=outcome,
            success=f.flag("success", outcome in _SUCCESS_OUTCOMES),
            scene=f.text("scene", ""),
            people=f.count("people"),
            segmenter=f.text("segmenter", ""),
            perception_hz=f.opt_number("perception_hz"),
            altitude_m=f.opt_number("altitude_m"),
            time_to_land_s=f.opt_number("time_to_land_s"),
            sim_time_s=f.number("sim_time_s", 0.0),
            frames=f.count("frames"),
            interventions=tuple(
                InterventionRecord.from_json(v, f"{f.at('interventions')}[{i}]")
                for i, v in enumerate(f.items("interventions"))
            ),
            latencies_s=f.numbers("latencies_s"),
            latencies_entered_s=f.numbers("latencies_entered_s")
            if "latencies_entered_s" in f.data
            else None,
            preempted_intrusions=f.count("preempted_intrusions"),
            intrusions=tuple(
                IntrusionRecord.from_json(v, f"{f.at('intrusions')}[{i}]")
                for i, v in enumerate(f.items("intrusions"))
            ),
            false_negatives=f.count("false_negatives"),
            false_negatives_unobserved=f.count("false_negatives_unobserved"),
            false_positive_interventions=f.count("false_positive_interventions"),
            preempted_interventions=f.count("preempted_interventions"),
            late_intrusions=f.count("late_intrusions"),
            unsafe_landing=f.flag("unsafe_landing", outcome in _UNSAFE_OUTCOMES),
            landing=f.opt_object("landing"),
            phases_s=f.number_map("phases_s"),
            timings_ms=f.number_map("timings_ms"),
            wall_s=f.number("wall_s", 0.0),
            cpu_s=f.number("cpu_s", 0.0),
            error=f.opt_text("error"),
            extra={k: v for k, v in f.data.items() if k not in known},
        )

    def to_json(self) -> dict[str, Any]:
        """The stored object (TrialResult's key order, then `error` and unknown keys)."""
        out: dict[str, Any] = {
            "seed": self.seed,
            "scene": self.scene,
            "people": self.people,
            "segmenter": self.segmenter,
            "perception_hz": self.perception_hz,
            "altitude_m": self.altitude_m,
            "outcome": self.outcome,
            "success": self.success,
            "time_to_land_s": self.time_to_land_s,
            "sim_time_s": self.sim_time_s,
            "frames": self.frames,
            "interventions": [iv.to_json() for iv in self.interventions],
            "latencies_s": list(self.latencies_s),
        }
        if self.latencies_entered_s is not None:
            out["latencies_entered_s"] = list(self.latencies_entered_s)
        out.update(
            {
                "preempted_intrusions": self.preempted_intrusions,
                "intrusions": [it.to_json() for it in self.intrusions],
                "false_negatives": self.false_negatives,
                "false_negatives_unobserved": self.false_negatives_unobserved,
                "false_positive_interventions": self.false_positive_interventions,
                "preempted_interventions": self.preempted_interventions,
                "late_intrusions": self.late_intrusions,
                "unsafe_landing": self.unsafe_landing,
                "landing": None if self.landing is None else dict(self.landing),
                "phases_s": dict(self.phases_s),
                "timings_ms": dict(self.timings_ms),
                "wall_s": self.wall_s,
                "cpu_s": self.cpu_s,
            }
        )
        if self.error is not None:
            out["error"] = self.error
        out.update(self.extra)
        return out

    @property
    def succeeded(self) -> bool:
        """Landed by the decided scoring: a clean landing, or one beside a late intrusion."""
        if self.unsafe_landing:
            return False
        return self.success or self.outcome == LATE_OUTCOME

    @property
    def succeeded_strict(self) -> bool:
        """Landed with nobody in the zone at all (late intrusions are failures)."""
        return self.success and not self.unsafe_landing

    @property
    def entered_latencies_s(self) -> tuple[float, ...]:
        """Latencies of the intrusions whose person entered before the intervention."""
        return self.latencies_s if self.latencies_entered_s is None else self.latencies_entered_s

    @property
    def late_times_s(self) -> tuple[float, ...]:
        """Entry times of the late intrusions."""
        return tuple(it.t_enter_s for it in self.intrusions if it.late)

    @property
    def false_positive_times_s(self) -> tuple[float, ...]:
        """Times of the interventions the truth monitor found no cause for."""
        return tuple(iv.t_s for iv in self.interventions if iv.cause == "false_positive")

    @property
    def guard_interventions(self) -> int:
        """Pauses / aborts for a person really in the guard ring (precautions, not FPs)."""
        return sum(1 for iv in self.interventions if iv.cause == "guard")


# -- the aggregate ---------------------------------------------------------------------------
def _quantile(values: Sequence[float], q: float) -> float | None:
    if not values:
        return None
    return round(float(np.quantile(np.asarray(values, dtype=np.float64), q)), 4)


@dataclass(frozen=True, slots=True)
class LatencyStats:
    """A latency distribution, seconds: count, p50, p95, max and the share under one second."""

    n: int
    p50: float | None
    p95: float | None
    max: float | None
    under_1s: float | None

    @classmethod
    def of(cls, values: Sequence[float]) -> LatencyStats:
        """The statistics of some latencies (None where there are none)."""
        if not values:
            return cls(0, None, None, None, None)
        a = np.asarray(values, dtype=np.float64)
        return cls(
            n=int(a.size),
            p50=_quantile(values, 0.5),
            p95=_quantile(values, 0.95),
            max=round(float(a.max()), 4),
            under_1s=round(float((a < 1.0).mean()), 4),
        )

    def to_json(self) -> dict[str, float | int | None]:
        """`{"n", "p50", "p95", "max", "under_1s"}`."""
        return {
            "n": self.n,
            "p50": self.p50,
            "p95": self.p95,
            "max": self.max,
            "under_1s": self.under_1s,
        }


@dataclass(frozen=True, slots=True)
class FlaggedTrial:
    """A trial listed by seed: one with late intrusions, or with false-positive interventions.

    Attributes:
        count: how many (the trial's own count).
        t_s: their times (entries, or interventions), seconds; may be fewer than `count` in
            files whose trials do not list them.
    """

    seed: int
    scene: str
    people: int
    outcome: str
    count: int
    t_s: tuple[float, ...]

    def to_json(self) -> dict[str, Any]:
        """`{"seed", "scene", "people", "outcome", "count", "t_s"}`."""
        return {
            "seed": self.seed,
            "scene": self.scene,
            "people": self.people,
            "outcome": self.outcome,
            "count": self.count,
            "t_s": [round(t, 4) for t in self.t_s],
        }


@dataclass(frozen=True, slots=True)
class RunInfo:
    """How the campaign ran (not a function of the trials): read back from the stored aggregate.

    Attributes:
        wall_s: the campaign's wall time, seconds.
        executor: "local" or "ray".
        workers: worker processes (or Ray CPUs).
        cpu_count: CPUs of the machine that ran it.
        load_avg_1m: its 1-minute load average at the end.
    """

    wall_s: float | None = None
    executor: str | None = None
    workers: int | None = None
    cpu_count: int | None = None
    load_avg_1m: float | None = None

    @classmethod
    def from_json(cls, data: Any, where: str = "aggregate") -> RunInfo:
        """The run fields of a stored aggregate (others are recomputed from the trials)."""
        f = _Fields(data, where)
        return cls(
            wall_s=f.opt_number("wall_s"),
            executor=f.opt_text("executor"),
            workers=None if f.data.get("workers") is None else f.integer("workers"),
            cpu_count=None if f.data.get("cpu_count") is None else f.integer("cpu_count"),
            load_avg_1m=f.opt_number("load_avg_1m"),
        )


@dataclass(frozen=True, slots=True)
class CampaignAggregate:
    """The campaign's figures (RESULTS.json `aggregate`), built by `aggregate_trials` only.

    Attributes:
        successes: trials landed by the decided scoring (late intrusions count as landed).
        successes_strict: trials landed with nobody in the zone (late intrusions fail).
        late_intrusions: late intrusions over all trials; `late_intrusion_trials` lists them.
        false_positive_trials: the trials with false-positive interventions, by seed.
        response_latency_s: every intrusion with an intervention; pre-empted ones count 0.
        response_latency_entered_s: those whose person entered before the intervention.
        time_to_land_s: p50 / p95 over the trials that landed (decided scoring).
        stage_ms_mean: mean over trials of each stage's mean time per frame, ms.
        segmenter, perception_hz, altitude_m: the first trial's (a campaign uses one of each).
    """

    trials: int
    successes: int
    successes_strict: int
    outcomes: Mapping[str, int]
    errors: int
    unsafe_landings: int
    false_negatives: int
    false_negatives_unobserved: int
    false_positive_interventions: int
    preempted_interventions: int
    interventions: int
    interventions_by_cause: Mapping[str, int]
    intrusions: int
    late_intrusions: int
    late_intrusion_trials: tuple[FlaggedTrial, ...]
    false_positive_trials: tuple[FlaggedTrial, ...]
    response_latency_s: LatencyStats
    response_latency_entered_s: LatencyStats
    preempted_intrusions: int
    time_to_land_s: tuple[float | None, float | None]
    cpu_s: float
    sim_time_s: float
    frames: int
    stage_ms_mean: Mapping[str, float]
    segmenter: str | None
    perception_hz: float | None
    altitude_m: float | None
    trial_wall_s_mean: float | None
    run: RunInfo = field(default_factory=RunInfo)

    @property
    def success_rate(self) -> float:
        """Share of trials landed, decided scoring (late intrusions count as landed)."""
        return self.successes / self.trials if self.trials else 0.0

    @property
    def success_rate_strict(self) -> float:
        """Share of trials landed with nobody in the zone at touchdown."""
        return self.successes_strict / self.trials if self.trials else 0.0

    @property
    def guard_interventions(self) -> int:
        """Pauses / aborts for a person really in the guard ring."""
        return int(self.interventions_by_cause.get("guard", 0))

    @property
    def timeouts(self) -> int:
        """Trials that never touched down."""
        return int(self.outcomes.get("timeout", 0))

    def to_json(self) -> dict[str, Any]:
        """The RESULTS.json `aggregate` object (the keys before the decided scoring kept)."""
        out: dict[str, Any] = {
            "trials": self.trials,
            "success_rate": round(self.success_rate, 6),
            "successes": self.successes,
            "success_rate_strict": round(self.success_rate_strict, 6),
            "successes_strict": self.successes_strict,
            "outcomes": dict(self.outcomes),
            "errors": self.errors,
            "unsafe_landings": self.unsafe_landings,
            "false_negatives": self.false_negatives,
            "false_negatives_unobserved": self.false_negatives_unobserved,
            "false_positive_interventions": self.false_positive_interventions,
            "false_positive_trials": [t.to_json() for t in self.false_positive_trials],
            "preempted_interventions": self.preempted_interventions,
            "interventions": self.interventions,
            "interventions_by_cause": dict(self.interventions_by_cause),
            "intrusions": self.intrusions,
            "late_intrusions": self.late_intrusions,
            "late_intrusion_trials": [t.to_json() for t in self.late_intrusion_trials],
            "response_latency_s": self.response_latency_s.to_json(),
            "response_latency_entered_s": self.response_latency_entered_s.to_json(),
            "preempted_intrusions": self.preempted_intrusions,
            "time_to_land_s": {"p50": self.time_to_land_s[0], "p95": self.time_to_land_s[1]},
            "cpu_s": self.cpu_s,
            "sim_time_s": self.sim_time_s,
            "frames": self.frames,
            "stage_ms_mean": dict(self.stage_ms_mean),
        }
        run = self.run
        for key, value in (
            ("wall_s", None if run.wall_s is None else round(run.wall_s, 3)),
            ("executor", run.executor),
            ("workers", run.workers),
            ("cpu_count", run.cpu_count),
            ("load_avg_1m", run.load_avg_1m),
            ("segmenter", self.segmenter),
            ("perception_hz", self.perception_hz),
            ("altitude_m", self.altitude_m),
            ("trial_wall_s_mean", self.trial_wall_s_mean),
        ):
            if value is not None:
                out[key] = value
        return out


def all_latencies_s(trials: Iterable[TrialRecord]) -> list[float]:
    """Every intrusion's response latency, trial by trial (pre-empted ones are 0)."""
    return [v for t in trials for v in t.latencies_s]


def landed_times_s(trials: Iterable[TrialRecord]) -> list[float]:
    """Time to land of the trials that landed by the decided scoring."""
    return [t.time_to_land_s for t in trials if t.succeeded and t.time_to_land_s is not None]


def _flagged(trials: Iterable[TrialRecord], *, late: bool) -> tuple[FlaggedTrial, ...]:
    out = []
    for t in trials:
        count = t.late_intrusions if late else t.false_positive_interventions
        times = t.late_times_s if late else t.false_positive_times_s
        if count or times:
            out.append(
                FlaggedTrial(t.seed, t.scene, t.people, t.outcome, max(count, len(times)), times)
            )
    return tuple(out)


def _counts(keys: Iterable[str]) -> dict[str, int]:
    out: dict[str, int] = {}
    for k in keys:
        out[k] = out.get(k, 0) + 1
    return out


def _stage_means(trials: Sequence[TrialRecord]) -> dict[str, float]:
    keys = sorted({k for t in trials for k in t.timings_ms})
    return {
        k: round(float(np.mean([t.timings_ms[k] for t in trials if k in t.timings_ms])), 3)
        for k in keys
    }


def aggregate_trials(
    trials: Sequence[TrialRecord], *, run: RunInfo | None = None
) -> CampaignAggregate:
    """The campaign's aggregate: the one function the campaign and the report both use."""
    ttl = landed_times_s(trials)
    causes = _counts(iv.cause for t in trials for iv in t.interventions)
    first = trials[0] if trials else None
    return CampaignAggregate(
        trials=len(trials),
        successes=sum(1 for t in trials if t.succeeded),
        successes_strict=sum(1 for t in trials if t.succeeded_strict),
        outcomes=_counts(t.outcome for t in trials),
        errors=sum(1 for t in trials if t.outcome == "error"),
        unsafe_landings=sum(1 for t in trials if t.unsafe_landing),
        false_negatives=sum(t.false_negatives for t in trials),
        false_negatives_unobserved=sum(t.false_negatives_unobserved for t in trials),
        false_positive_interventions=sum(t.false_positive_interventions for t in trials),
        preempted_interventions=sum(t.preempted_interventions for t in trials),
        interventions=sum(len(t.interventions) for t in trials),
        interventions_by_cause={c: causes[c] for c in sorted(causes)},
        intrusions=sum(len(t.intrusions) for t in trials),
        late_intrusions=sum(t.late_intrusions for t in trials),
        late_intrusion_trials=_flagged(trials, late=True),
        false_positive_trials=_flagged(trials, late=False),
        response_latency_s=LatencyStats.of(all_latencies_s(trials)),
        response_latency_entered_s=LatencyStats.of(
            [v for t in trials for v in t.entered_latencies_s]
        ),
        preempted_intrusions=sum(t.preempted_intrusions for t in trials),
        time_to_land_s=(_quantile(ttl, 0.5), _quantile(ttl, 0.95)),
        cpu_s=round(sum(t.cpu_s for t in trials), 3),
        sim_time_s=round(sum(t.sim_time_s for t in trials), 3),
        frames=sum(t.frames for t in trials),
        stage_ms_mean=_stage_means(trials),
        segmenter=first.segmenter if first else None,
        perception_hz=first.perception_hz if first else None,
        altitude_m=first.altitude_m if first else None,
        trial_wall_s_mean=round(float(np.mean([t.wall_s for t in trials])), 3) if trials else None,
        run=run or RunInfo(),
    )


# -- RESULTS.json ----------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class CampaignResults:
    """A campaign: its trials in plan order and their aggregate."""

    aggregate: CampaignAggregate
    trials: tuple[TrialRecord, ...]

    @classmethod
    def of(cls, trials: Iterable[TrialRecord], *, run: RunInfo | None = None) -> CampaignResults:
        """Trials and the aggregate `aggregate_trials` makes of them."""
        t = tuple(trials)
        return cls(aggregate_trials(t, run=run), t)

    @classmethod
    def from_json(cls, data: Any) -> CampaignResults:
        """Read stored results: the trials checked, the aggregate recomputed from them.

        Only the run fields (`RunInfo`: wall time, executor, workers, load) come from the stored
        aggregate; every figure is `aggregate_trials` of the trials read back.

        Raises:
            InvalidInputError: not `{"aggregate": {...}, "trials": [...]}`, no trials, or a bad
                field (one line naming it).
        """
        if not isinstance(data, dict) or not isinstance(data.get("trials"), list):
            raise InvalidInputError(
                "not a campaign RESULTS.json (expected an object with 'aggregate' and 'trials')"
            )
        agg = data.get("aggregate", {})
        if not isinstance(agg, dict):
            raise InvalidInputError("'aggregate' must be an object")
        if not data["trials"]:
            raise InvalidInputError("a campaign RESULTS.json with no trials")
        trials = [TrialRecord.from_json(t, f"trials[{i}]") for i, t in enumerate(data["trials"])]
        return cls.of(trials, run=RunInfo.from_json(agg))

    def to_json(self) -> dict[str, Any]:
        """`{"aggregate": ..., "trials": [...]}`, the RESULTS.json content."""
        return {
            "aggregate": self.aggregate.to_json(),
            "trials": [t.to_json() for t in self.trials],
        }


def load_results(path: str | Path) -> CampaignResults:
    """Read and check a campaign RESULTS.json.

    Raises:
        InvalidInputError: unreadable, not JSON, not campaign results, or a bad field; one
            line that starts with the path.
    """
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except OSError as err:
        raise InvalidInputError(f"{p}: cannot read ({err.strerror or err})") from err
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise InvalidInputError(f"{p}: not a campaign RESULTS.json (invalid JSON: {err})") from err
    try:
        return CampaignResults.from_json(data)
    except InvalidInputError as err:
        raise InvalidInputError(f"{p}: {err}") from err
