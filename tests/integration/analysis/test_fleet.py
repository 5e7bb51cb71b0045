"""`safeland report DIR`: the fleet report over a library folder (HTML + --json), ranked by how
much each flight needs a look; on Ray it gives the local result."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from safeland.analysis.fleet import fleet_report
from safeland.cli.main import main
from tests.conftest import REPO


def _fleet(d: Path, shared_dir: Path) -> Path:
    d.mkdir()
    logs = shared_dir / "data" / "logs"
    shutil.copy(logs / "px4_sample_log_small.ulg", d / "px4.ulg")
    shutil.copy(REPO / "tests/unit/analysis/data/truth_excerpt_results.json", d / "RESULTS.json")
    shutil.copy(REPO / "replays/pause_resume.mcap", d / "pause_resume.mcap")
    shutil.copy(REPO / "replays/clean_landing.mcap", d / "clean_landing.mcap")
    (d / "junk.dat").write_bytes(b"\x00junk\xff" * 50)
    return d


def test_report_dir_writes_the_fleet_report(
    tmp_path: Path, shared_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    d = _fleet(tmp_path / "fleet", shared_dir)
    html, js = tmp_path / "fleet.html", tmp_path / "fleet.json"
    argv = ["report", str(d), "--out", str(html), "--json", str(js), "--workers", "1"]
    assert main(argv) == 0
    line = capsys.readouterr().out
    assert line.startswith("fleet: 5 flight(s) (1 refused)") and "5 read now" in line
    data = json.loads(js.read_text())
    flights = {f["name"]: f for f in data["flights"]}
    assert set(flights) == {"px4.ulg", "RESULTS.json", "pause_resume.mcap", "clean_landing.mcap",
                            "junk.dat"}  # fmt: skip
    for f in data["flights"]:
        assert {"name", "format", "outcome", "interventions", "latency_p95_s", "false_positives",
                "needs_look"} <= set(f)  # fmt: skip
    # ranked: the score never rises down the list
    scores = [f["needs_look"] for f in data["flights"]]
    assert scores == sorted(scores, reverse=True)
    pr, clean = flights["pause_resume.mcap"], flights["clean_landing.mcap"]
    assert pr["interventions"] >= 1 and pr["latency_p95_s"] is not None
    assert clean["interventions"] == 0 and clean["needs_look"] == 0
    assert flights["px4.ulg"]["format"] == "ulog" and flights["px4.ulg"]["interventions"] is None
    assert flights["junk.dat"]["status"] == "refused" and flights["junk.dat"]["message"]
    t = data["totals"]
    assert t["flights"] == 5 and t["refused"] == 1
    ok = [f for f in data["flights"] if f["status"] == "ok"]
    assert t["interventions"] == sum(f["interventions"] or 0 for f in ok)
    assert t["false_positives"] == sum(f["false_positives"] or 0 for f in ok)
    # every latency of every flight: the campaign's 13 and the recordings'
    assert t["latency_s"]["n"] >= 14
    page = html.read_text()
    assert "SafeLand fleet report" in page and "<svg" in page and "junk.dat" in page
    assert "http://" not in page.replace("http://www.w3.org/2000/svg", "")
    # again: everything from the index
    assert main(argv) == 0
    assert "0 read now, 5 from the index" in capsys.readouterr().out
    assert json.loads(js.read_text()) == data


@pytest.mark.timeout(600)
def test_fleet_on_ray_gives_the_local_result(tmp_path: Path, shared_dir: Path) -> None:
    ray = pytest.importorskip("ray")
    a = _fleet(tmp_path / "a", shared_dir)
    b = tmp_path / "b"
    shutil.copytree(a, b, copy_function=shutil.copy2)  # same mtimes: the dates agree
    local, _ = fleet_report(a, workers=2)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        remote, changes = fleet_report(b, executor="ray")
    finally:
        ray.shutdown()
    assert len(changes.read) == 5
    assert remote.to_json() == local.to_json()
