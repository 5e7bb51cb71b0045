"""Damage the fuzzing found, rebuilt by hand in real logs: each read or refused in one line,
within the fuzzer's CPU limit (`fuzz_readers.run_case`; a loop that swallows the CPU timer is
ended by the subprocess's wall-clock timeout)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from safeland.recording.autopilot_log import read_autopilot_log
from tests.integration.security.fuzz_readers import LOGS, REPO, run_case

DATAFLASH = LOGS / "ardupilot_pymavlink_test.bin"
ULOG = LOGS / "px4_sample_log_small.ulg"
FMT = b"\xa3\x95\x80"

pytestmark = pytest.mark.skipif(
    not (DATAFLASH.exists() and ULOG.exists()), reason="needs ../shared/data/logs"
)


def _fmt_offset(data: bytes, name: bytes) -> int:
    """Offset of the FMT record defining `name` (header, type, length, name, format, columns)."""
    at = data.find(FMT)
    while at >= 0:
        if data[at + 5 : at + 9].rstrip(b"\0") == name:
            return at
        at = data.find(FMT, at + 1)
    raise AssertionError(f"no FMT for {name!r}")


def test_dataflash_format_of_length_zero_does_not_loop(tmp_path: Path) -> None:
    data = bytearray(DATAFLASH.read_bytes())
    at = _fmt_offset(data, b"ATT")
    data[at + 4 : at + 89] = bytes(85)  # length 0: pymavlink stepped back onto the same record
    bad = tmp_path / "fmt_len0.bin"
    bad.write_bytes(data)
    code = (
        "import json, sys; from tests.integration.security.fuzz_readers import run_case; "
        "print(json.dumps(run_case('dataflash', __import__('pathlib').Path(sys.argv[1]), 5.0)))"
    )
    try:
        proc = subprocess.run(
            [sys.executable, "-c", code, str(bad)],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=120,
        )
    except subprocess.TimeoutExpired:
        pytest.fail("the DataFlash reader looped on a format of length 0")
    outcome, detail, cpu_s = json.loads(proc.stdout.strip().splitlines()[-1])
    assert outcome in ("read", "refused"), detail
    assert cpu_s < 5.0


def test_dataflash_field_renamed_by_damage_is_skipped_and_said(tmp_path: Path) -> None:
    data = bytearray(DATAFLASH.read_bytes())
    at = _fmt_offset(data, b"ATT")
    cols = at + 25
    i = data.index(b",Roll,", cols)
    data[i : i + 6] = b",Rxll,"  # ATT records lose their Roll (AttributeError in DFReader)
    bad = tmp_path / "att_renamed.bin"
    bad.write_bytes(data)
    good = read_autopilot_log(DATAFLASH)
    log = read_autopilot_log(bad)
    assert any("without the fields of their type" in p and "ATT" in p for p in log.problems)
    assert len(log.modes) == len(good.modes)  # the rest of the log is read as before


def test_ulog_field_renamed_by_damage_is_one_line(tmp_path: Path) -> None:
    data = ULOG.read_bytes()
    assert data.count(b" nav_state;") == 1
    bad = tmp_path / "renamed.ulg"
    bad.write_bytes(data.replace(b" nav_state;", b" nav_stbte;"))
    outcome, detail, _ = run_case("ulog", bad, 5.0)
    assert outcome == "refused", detail
    assert "lacks its field 'nav_state'" in detail and "\n" not in detail
