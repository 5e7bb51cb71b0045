"""The report on closed-loop trials (real LandingTree, simulator, recorder) agrees with the
simulator's own truth monitor: the same intrusions and latencies, the same false positives."""

from __future__ import annotations

from pathlib import Path

import pytest

from safeland.analysis.load import load_flight_streams
from safeland.analysis.metrics import flight_metrics
from safeland.core.classes import Cls
from safeland.core.config import SafelandConfig, config_from_dict
from safeland.core.pipeline import Frame
from safeland.core.segmenter import Segmentation
from safeland.recording.recorder import Recorder
from safeland.segmentation.truth import TruthSegmenter
from safeland.sim.trial import ClosedLoop, TrialResult


def _config(**behavior: float) -> SafelandConfig:
    # the seeds' events (an intrusion, a reroute) were picked under the simulator's earlier
    # 60-degree camera; these tests check the metrics agree, not what a wider view would see
    return config_from_dict(
        {
            "camera": {"width_px": 320, "height_px": 240},
            "sim": {"camera_hfov_deg": 60.0},
            "behavior": behavior,
        }
    )


class LowBlob:
    """Truth segmentation plus one false person blob at the image centre on the first `frames`
    frames below `below_agl_m` (the drone is then over its spot, so the blob is in the zone)."""

    name = "false-blob"

    def __init__(self, *, below_agl_m: float = 8.0, frames: int = 3, size_px: int = 3) -> None:
        self.inner = TruthSegmenter(downsample=4)
        self.below, self.left, self.size = below_agl_m, frames, size_px
        self.painted_ns: list[int] = []

    def segment(self, frame: Frame) -> Segmentation:
        seg = self.inner.segment(frame)
        if self.left <= 0 or frame.agl_m >= self.below:
            return seg
        self.left -= 1
        probs = seg.probs.copy()
        _, h, w = probs.shape
        r0, c0 = h // 2 - self.size // 2, w // 2 - self.size // 2
        probs[:, r0 : r0 + self.size, c0 : c0 + self.size] = 0.0
        probs[Cls.PERSON, r0 : r0 + self.size, c0 : c0 + self.size] = 1.0
        self.painted_ns.append(frame.stamp_ns)
        return Segmentation(probs, seg.camera)


def _record(path: Path, config: SafelandConfig | None = None, **kw: object) -> TrialResult:
    with Recorder(path) as rec:
        loop = ClosedLoop(config or _config(), altitude_m=20.0, perception_hz=5.0, sink=rec, **kw)  # type: ignore[arg-type]
        try:
            return loop.run()
        finally:
            loop.close()


def test_intrusion_latency_agrees_with_the_truth_monitor(tmp_path: Path) -> None:
    path = tmp_path / "intruder.mcap"
    # the seed's intruder walks into the zone mid-descent; with the guard ring (default) the tree
    # pauses before they cross r_safe (pre-empted, latency 0), so the paper's tree is used here
    res = _record(path, _config(guard_m=0.0), seed=2, people=4)
    # the monitor's intrusions whose person entered the guarded zone and got an intervention
    entered = [
        i
        for i in res.intrusions
        if i.get("t_intervention_s") is not None and not i.get("preempted") and not i["late"]
    ]
    assert len(entered) == 1
    sim = entered[0]
    m = flight_metrics(load_flight_streams(path, progress=False), r_safe_m=3.0)
    # both score with safeland.core.events: the same intrusions, the pre-empted one included (the
    # person the first abort left behind enters the zone it left), in the same order
    assert [(i.person, i.response, i.pre_empted) for i in m.intrusions] == [
        (i["person"], i["intervention"], i["pre_empted"]) for i in res.intrusions
    ]
    (it,) = [i for i in m.intrusions if i.response_ns is not None and not i.pre_empted]
    # the monitor samples people at 50 Hz, the recording at 5 Hz (entry interpolated between
    # frames); simulated time stands still while the pipeline runs, so neither adds compute time
    assert it.t_s == pytest.approx(sim["t_enter_s"], abs=0.03)
    assert it.latency_s == pytest.approx(sim["latency_s"], abs=0.03)
    for ours, theirs in zip(m.intrusions, res.intrusions, strict=True):
        assert ours.t_s == pytest.approx(theirs["t_enter_s"], abs=0.03)
        assert ours.latency_s == pytest.approx(theirs["latency_s"], abs=0.03)
    assert len(m.false_negatives) == res.false_negatives == 0
    assert len(m.false_positives) == res.false_positive_interventions == 0
    assert m.outcome == "landed" and res.outcome == "landed"


def test_false_blob_costs_one_abort_and_the_report_measures_the_delay(tmp_path: Path) -> None:
    blob = LowBlob()
    res_blob = _record(tmp_path / "blob.mcap", seed=4, people=0, segmenter=blob)
    res_clean = _record(tmp_path / "clean.mcap", seed=4, people=0, segmenter="truth")
    assert len(blob.painted_ns) == 3
    assert res_blob.false_positive_interventions == 1  # the simulator's own verdict
    m = flight_metrics(load_flight_streams(tmp_path / "blob.mcap", progress=False), r_safe_m=3.0)
    assert m.intrusions == [] and m.false_negatives == []
    assert len(m.false_positives) == 1
    fp = m.false_positives[0]
    assert fp.kind == "intervention" and fp.response == res_blob.interventions[0]["kind"]
    assert fp.t_s == pytest.approx(res_blob.interventions[0]["t_s"], abs=1e-6)
    assert fp.seg_frames >= 1 and fp.recovered
    assert res_blob.time_to_land_s is not None and res_clean.time_to_land_s is not None
    delay = res_blob.time_to_land_s - res_clean.time_to_land_s
    assert delay > 1.0
    assert fp.duration_s == pytest.approx(delay, abs=0.5)
    clean = flight_metrics(load_flight_streams(tmp_path / "clean.mcap", progress=False))
    assert clean.false_positives == [] and clean.interventions == []


def test_operator_pause_is_an_operator_action_not_an_intervention(tmp_path: Path) -> None:
    from safeland.analysis.flight_report import flight_report_html
    from safeland.core.operator import Pause, Resume

    path = tmp_path / "operator.mcap"
    with Recorder(path) as rec:
        loop = ClosedLoop(_config(), seed=4, people=0, altitude_m=20.0, perception_hz=5.0, sink=rec)
        try:
            sent: list[str] = []
            for tick in loop:
                if tick.t_s >= 6.0 and not sent:
                    loop.submit(Pause(client_id="op1", stamp_ns=tick.frame.stamp_ns))
                    sent.append("pause")
                elif tick.t_s >= 8.0 and sent == ["pause"]:
                    loop.submit(Resume(client_id="op1", stamp_ns=tick.frame.stamp_ns))
                    sent.append("resume")
        finally:
            loop.close()
    assert loop.result is not None and loop.result.outcome == "landed"
    s = load_flight_streams(path, progress=False)
    m = flight_metrics(s, r_safe_m=3.0)
    assert m.interventions == [] and m.false_positives == [] and m.intrusions == []
    commands = [e.data.get("command") for e in m.operator_actions if e.kind == "operator"]
    assert commands == ["Pause", "Resume"]
    assert any(e.kind == "pause" and e.data.get("source") == "operator" for e in m.operator_actions)
    html = flight_report_html(s, m)
    assert "op1" in html and "operator pause" in html and "OPERATOR_HOLD" in html


def test_noisy_segmenter_false_positives_agree_with_the_truth_monitor(tmp_path: Path) -> None:
    cfg = config_from_dict(
        {
            "camera": {"width_px": 320, "height_px": 240},
            # seed 3's false alarm was found under the earlier 60-degree simulated camera
            "sim": {"noise_false_person_rate": 0.3, "camera_hfov_deg": 60.0},
        }
    )
    path = tmp_path / "noisy.mcap"
    with Recorder(path) as rec:
        loop = ClosedLoop(
            cfg, seed=3, people=3, segmenter="noisy", altitude_m=20.0, perception_hz=5.0, sink=rec
        )
        try:
            res = loop.run()
        finally:
            loop.close()
    assert res.false_positive_interventions >= 1  # the noise made the tree abort for nothing
    m = flight_metrics(load_flight_streams(path, progress=False), r_safe_m=3.0)
    ours = sorted(round(f.t_s, 2) for f in m.false_positives if f.kind == "intervention")
    theirs = sorted(
        round(iv["t_s"], 2) for iv in res.interventions if iv["cause"] == "false_positive"
    )
    # the recording has no terrain truth: a person-triggered abort with nobody there is a false
    # positive to the report even when the simulator's monitor, which knows the terrain, finds
    # unsafe ground in that zone and calls the abort justified ("ground"); nothing else may differ
    ground = {round(iv["t_s"], 2) for iv in res.interventions if iv["cause"] == "ground"}
    assert theirs and set(theirs) <= set(ours)
    assert set(ours) - set(theirs) <= ground
    assert all(f.duration_s > 0 for f in m.false_positives)
