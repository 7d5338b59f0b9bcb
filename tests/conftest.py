"""Fixtures shared by the test suite: free ports, configs, and child processes that are always reaped."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def bus_port() -> int:
    return free_port()


@pytest.fixture
def write_config(tmp_path: Path, bus_port: int) -> Callable[..., Path]:
    """Write a TOML config on this test's private bus port; extra text is appended."""

    def write(extra: str = "", name: str = "sextant.toml", data_dir: Path | None = None) -> Path:
        path = tmp_path / name
        path.write_text(
            f'[bus]\nmode = "embedded"\nport = {bus_port}\n\n'
            f'[service]\ndata_dir = "{data_dir or tmp_path}"\nhealth_period_s = 0.5\n\n{extra}'
        )
        return path

    return write


class Processes:
    """Child processes of a test; every one is killed when the test ends."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen[str]] = []

    def start(self, argv: list[str], **kwargs) -> subprocess.Popen[str]:
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        proc = subprocess.Popen(
            argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, **kwargs
        )
        self.procs.append(proc)
        return proc

    def sextant(self, *args: str) -> subprocess.Popen[str]:
        return self.start([sys.executable, "-m", "sextant", *args])

    def script(self, name: str, *args: str) -> subprocess.Popen[str]:
        return self.start([sys.executable, str(ROOT / "tests" / "helpers" / name), *args])

    def kill_all(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGKILL)
            proc.wait()


@pytest.fixture
def procs() -> Iterator[Processes]:
    p = Processes()
    try:
        yield p
    finally:
        p.kill_all()


def wait_for(predicate: Callable[[], object], timeout_s: float, what: str, period_s: float = 0.05):
    """Poll ``predicate`` until it returns something truthy; fail naming ``what`` on timeout."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(period_s)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


def read_line_with(proc: subprocess.Popen[str], needle: str, timeout_s: float) -> str:
    """Read ``proc``'s output until a line contains ``needle``."""
    deadline = time.monotonic() + timeout_s
    assert proc.stdout is not None
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if needle in line:
            return line
        if not line and proc.poll() is not None:
            break
    raise AssertionError(f"process {proc.args} never printed {needle!r}")


@pytest.fixture
def browser(tmp_path: Path) -> Iterator[object]:
    """A headless Chromium driven over chromedriver (``tests/mission/test_ui_browser.WebDriver``)."""
    from tests.mission.test_ui_browser import CHROMEDRIVER, WebDriver, _up

    port = free_port()
    proc = subprocess.Popen(
        [str(CHROMEDRIVER), f"--port={port}"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    try:
        wait_for(lambda: _up(f"http://127.0.0.1:{port}/status"), 20, "chromedriver")
        driver = WebDriver(port, tmp_path / "chrome")
        yield driver
        driver.quit()
    finally:
        proc.terminate()
        proc.wait(10)
