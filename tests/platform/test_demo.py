"""``sextant demo``: the launcher brings up the configured services on loopback and stops them."""

from __future__ import annotations

import socket
import subprocess
import sys

from sextant.services.recorder.mcap_io import recording_info


def test_demo_runs_the_services_and_records(tmp_path, bus_port):
    config = tmp_path / "demo.toml"
    config.write_text(
        f'[bus]\nport = {bus_port}\n[service]\ndata_dir = "{tmp_path}"\nhealth_period_s = 0.5\n'
        f'[demo]\nvenue = {{ kind = "hall", seed = 3, directory = "{tmp_path}/venue" }}\n'
        'processes = [{ service = "basestation", robot = "base" }, { service = "recorder", robot = "base" },'
        ' { service = "sim", robot = "r1" }]\n'
        f'[recorder]\nkeyexprs = ["sx/r1/**"]\n[sim]\nvenue = "{tmp_path}/venue"\n'
    )
    result = subprocess.run(
        [sys.executable, "-m", "sextant", "demo", "--config", str(config), "--duration", "10"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert "services seen: base/basestation, base/recorder, r1/sim" in result.stderr
    (recording,) = (tmp_path / "recordings").glob("*.mcap")
    info = recording_info(recording)
    topics = {c.topic for c in info.channels}
    assert {"sx/r1/odom", "sx/r1/scan", "sx/r1/truth"} <= topics and info.damage is None


def test_a_second_demo_on_the_same_ports_is_refused(tmp_path, bus_port):
    config = tmp_path / "demo.toml"
    config.write_text(
        f'[bus]\nport = {bus_port}\n[demo]\nprocesses = [{{ service = "sim", robot = "r1" }}]\n'
        f'[sim]\nvenue = "{tmp_path}/venue"\n'
    )
    with socket.socket() as first:  # the first demo's rendezvous
        first.bind(("127.0.0.1", bus_port))
        first.listen()
        result = subprocess.run(
            [sys.executable, "-m", "sextant", "demo", "--config", str(config), "--duration", "5"],
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert result.returncode == 2, result.stderr
    assert f"[bus] port {bus_port} in use: another demo or Sextant service" in result.stderr
    assert "Traceback" not in result.stderr and not (tmp_path / "venue").exists()
