"""`safeland serve`'s page in a real Chromium, on 127.0.0.1: a real log uploaded through the page
appears in the library, a garbage file gets the readers' one-line refusal and is not stored, an
oversize file is refused before it is sent; two flights compared, one opened, back in one click."""

from __future__ import annotations

import base64
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.browser.conftest import wait_until
from tests.conftest import REPO
from webui.library import LibraryApp, build_library

pytestmark = [pytest.mark.browser, pytest.mark.timeout(300)]


@pytest.fixture
def library(tmp_path: Path) -> Iterator[LibraryApp]:
    d = tmp_path / "lib"
    d.mkdir()
    shutil.copy(REPO / "replays" / "clean_landing.mcap", d / "clean_landing.mcap")
    app = build_library(d, port=0, rescan_s=0)
    try:
        wait_until(lambda: not app._scanner.is_alive(), 60, "the first scan")
        yield app
    finally:
        app.stop()


def _open(page: Any, url: str, total: int) -> None:
    page.goto(url, wait_until="domcontentloaded")
    page.locator(f"#sl-library[data-total='{total}']").first.wait_for(timeout=45_000)


def _upload(page: Any, path: Path) -> tuple[str, str]:
    """Pick a file in the page's upload button; (state, text) of the status once settled."""
    status = page.locator("#sl-upload-status").first
    before = _status(status)
    page.locator("input[type=file]").first.set_input_files(str(path))
    seen: list[tuple[str, str]] = []

    def settled() -> bool:
        seen.append(_status(status))  # state and text read together: never one of each
        return seen[-1][0] in ("ok", "refused") and seen[-1] != before

    wait_until(settled, 60, f"the page to say what became of {path.name}")
    return seen[-1]


def _status(status: Any) -> tuple[str, str]:
    state, text = status.evaluate("e => [e.dataset.state, e.innerText]")
    return str(state), str(text)


def _choose(page: Any, label: str, option: str) -> None:
    page.locator(
        f"xpath=//p[normalize-space()='{label}']"
        "/ancestor::div[contains(@class,'mantine-Flex-root')][1]//input"
    ).first.click()
    page.get_by_role("option", name=option, exact=True).click()


def _rows(page: Any) -> dict[str, str]:
    rows = page.locator("#sl-library tbody tr")
    return {
        str(rows.nth(i).get_attribute("data-name")): str(rows.nth(i).inner_text())
        for i in range(rows.count())
    }


def test_upload_a_real_log_and_a_garbage_file(
    library: LibraryApp, new_page: Any, shared_dir: Path, tmp_path: Path
) -> None:
    page = new_page()
    _open(page, library.url, 1)
    log = shared_dir / "data" / "logs" / "px4_sample_log_small.ulg"
    state, text = _upload(page, log)
    assert state == "ok", text
    assert text.startswith("px4_sample_log_small.ulg: stored as uploads/") and "(ulog)" in text
    page.locator("#sl-library[data-total='2']").first.wait_for(timeout=20_000)
    rows = _rows(page)
    up = [n for n in rows if n.startswith("uploads/")]
    assert len(up) == 1 and up[0].endswith(".ulg") and "ulog" in rows[up[0]]
    assert "landed" in rows[up[0]] and "2021-04-21" in rows[up[0]]
    assert (library.index.root / up[0]).read_bytes() == log.read_bytes()

    garbage = tmp_path / "holiday photos.ulg"
    garbage.write_bytes(b"\x00garbage\xff" * 300)
    state, text = _upload(page, garbage)
    assert state == "refused"
    assert text.startswith("holiday photos.ulg: not a recording (first bytes 00 67 61 72")
    assert "\n" not in text.strip()
    assert len(_rows(page)) == 2  # not listed, not stored
    stored = sorted(p.name for p in (library.index.root / "uploads").iterdir())
    assert stored == [up[0].split("/")[1]]
    assert not any((library.index.root / ".upload-tmp").iterdir())

    # compare the upload with the recording, back, open the log's telemetry review, back
    for name in ("clean_landing.mcap", up[0]):
        _choose(page, "Flight", name)
        page.get_by_role("button", name="Add to compare", exact=True).click()
        page.locator("text=Compare: ").filter(has_text=name).first.wait_for(timeout=10_000)
    page.get_by_role("button", name="Compare", exact=True).click()
    view = page.locator("#sl-view[data-kind='compare'][data-n='2']").first
    view.wait_for(timeout=60_000)
    doc = str(view.locator("iframe").get_attribute("srcdoc"))
    assert "Descent profiles, aligned on touchdown" in doc and up[0] in doc
    assert page.locator("#sl-library").count() == 0 or not page.locator("#sl-library").is_visible()
    page.get_by_role("button", name="Back to library", exact=True).click()
    page.locator("#sl-library").first.wait_for(state="visible", timeout=10_000)

    _choose(page, "Flight", up[0])
    page.get_by_role("button", name="Open", exact=True).click()
    link = page.locator("#sl-open-link").first
    link.wait_for(timeout=60_000)
    assert page.locator("#sl-view[data-kind='telemetry review']").count() == 1
    # the next page loads viser's client again: slow on a loaded machine, so wait for what it
    # shows rather than for the navigation to settle inside the click
    link.click(no_wait_after=True)
    back = page.locator("a:has-text('Back to the library')").first
    back.wait_for(timeout=90_000)
    assert page.url != library.url
    back.click(no_wait_after=True)
    page.locator("#sl-library[data-total='2']").first.wait_for(timeout=90_000)
    assert page.url == library.url


def test_oversize_is_refused_before_it_is_sent(
    tmp_path: Path, new_page: Any, shared_dir: Path
) -> None:
    d = tmp_path / "small"
    app = build_library(d, port=0, rescan_s=0, max_upload_mb=0.5)
    try:
        page = new_page()
        _open(page, app.url, 0)
        state, text = _upload(page, shared_dir / "data" / "logs" / "ardupilot_vtol.tlog")
        assert state == "refused"
        assert text == (
            "ardupilot_vtol.tlog: 1.0 MB is over this server's upload limit of 0.5 MB "
            "(--max-upload-mb); nothing was stored"
        )
        assert not (d / "uploads").exists() and app.index.summaries() == []
        # the server keeps serving: a file under the limit goes through
        state, text = _upload(page, shared_dir / "data" / "logs" / "ardupilot_pymavlink_test.bin")
        assert state == "ok", text
    finally:
        app.stop()


def _drop(page: Any, path: Path) -> tuple[str, str]:
    """Drop a file onto the page's drop zone as a browser does (a DataTransfer holding it)."""
    status = page.locator("#sl-upload-status").first
    before = _status(status)
    dt = page.evaluate_handle(
        """([name, b64]) => {
            const bin = Uint8Array.from(atob(b64), (c) => c.charCodeAt(0));
            const dt = new DataTransfer();
            dt.items.add(new File([bin], name));
            return dt;
        }""",
        [path.name, base64.b64encode(path.read_bytes()).decode()],
    )
    page.dispatch_event("#sl-drop", "dragover", {"dataTransfer": dt})
    assert page.locator("#sl-drop").first.get_attribute("data-over") == "1"
    page.dispatch_event("#sl-drop", "drop", {"dataTransfer": dt})
    seen: list[tuple[str, str]] = []

    def settled() -> bool:
        seen.append(_status(status))
        return seen[-1][0] in ("ok", "refused") and seen[-1] != before

    wait_until(settled, 60, f"the page to say what became of the dropped {path.name}")
    return seen[-1]


def test_a_file_dropped_on_the_page_is_uploaded(
    library: LibraryApp, new_page: Any, shared_dir: Path, tmp_path: Path
) -> None:
    page = new_page()
    _open(page, library.url, 1)
    state, text = _drop(page, shared_dir / "data" / "logs" / "ardupilot_vtol.tlog")
    assert state == "ok" and text.startswith("ardupilot_vtol.tlog: stored as uploads/"), text
    assert page.locator("#sl-drop").first.get_attribute("data-dropped") == "ardupilot_vtol.tlog"
    page.locator("#sl-library[data-total='2']").first.wait_for(timeout=20_000)
    garbage = tmp_path / "notes.tlog"
    garbage.write_bytes(b"not a log at all\n" * 50)
    state, text = _drop(page, garbage)
    assert state == "refused" and text.startswith("notes.tlog: "), text
    assert page.url == library.url  # the browser did not leave the page to show the file
    assert len(list((library.index.root / "uploads").iterdir())) == 1
