"""``sextant deploy install`` and ``sextant certs`` through the command line, into a scratch root;
the units checked by ``systemd-analyze verify``; the services' sd_notify over a real socket."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from sextant.deploy import certs, examples, mote, units
from sextant.deploy.router import load_router_config
from sextant.errors import CommandError
from sextant.services.bus.config import from_table
from sextant.services.bus.session import BusConfig
from tests.conftest import ROOT

SEXTANT = [sys.executable, "-m", "sextant"]


def sextant(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*SEXTANT, *args], capture_output=True, text=True, timeout=60)


@pytest.fixture(scope="module")
def pki(tmp_path_factory: pytest.TempPathFactory) -> Path:
    directory = tmp_path_factory.mktemp("pki") / "fleet"
    for args in (["init"], ["robot", "r1"], ["base", "--host", "10.10.0.1"]):
        done = sextant("certs", "--dir", str(directory), *args)
        assert done.returncode == 0, done.stderr
        assert "PRIVATE KEY" not in done.stdout + done.stderr
    return directory


def verify(unit_dir: Path, services: list[str]) -> str:
    """``systemd-analyze verify`` of every unit, the template through one instance per service."""
    names = [p.name for p in unit_dir.glob("sextant*") if p.is_file() and p.name != "sextant@.service"]
    names += [f"sextant@{s}.service" for s in services]
    done = subprocess.run(
        ["systemd-analyze", "verify", "--man=no", *(str(unit_dir / n) for n in names)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    return (done.stdout + done.stderr).strip() + ("" if done.returncode == 0 else f" (rc {done.returncode})")


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd is not installed")
@pytest.mark.parametrize("role,name", [("robot", "r1"), ("base", "base")])
def test_install_writes_verified_units_configs_and_enables_the_target(
    role: str, name: str, pki: Path, tmp_path: Path
) -> None:
    root = tmp_path / "root"
    endpoints = "tls/10.10.0.1:7447,tls/10.20.0.1:7447"
    done = sextant("deploy", "install", "--role", role, "--robot", name, "--root", str(root),
                   "--pki", str(pki), "--fleet", "r1,r2", "--base", endpoints)  # fmt: skip
    assert done.returncode == 0, done.stderr
    unit_dir = root / units.UNIT_DIR
    assert (unit_dir / "multi-user.target.wants" / f"sextant-{role}.target").is_symlink()
    assert verify(unit_dir, units.ROLE_SERVICES[role]) == ""
    template = (unit_dir / "sextant@.service").read_text()
    for line in ("Restart=on-failure", "WatchdogSec=30", "Type=notify", "After=network-online.target"):
        assert line in template
    target = (unit_dir / f"sextant-{role}.target").read_text()
    assert all(f"sextant@{s}.service" in target for s in units.ROLE_SERVICES[role])

    assert "User=sextant" in template and "SupplementaryGroups=dialout video" in template
    passwd = (root / "etc" / "passwd").read_text().splitlines()
    users = {line.split(":")[0]: line.split(":") for line in passwd}
    assert "sextant" in users, "systemd-sysusers did not make the services' user"
    etc = root / "etc" / "sextant"
    key = etc / "pki" / f"{name}.key"
    assert key.stat().st_uid == int(users["sextant"][2]), "the services' user cannot read its key"
    assert (etc / "sextant.env").read_text() == f"SEXTANT_ROBOT={name}\n"
    assert (etc / "pki" / f"{name}.key").stat().st_mode & 0o077 == 0
    assert not (etc / "pki" / "ca.key").exists(), "the CA key must stay on the operator's machine"
    config = etc / "sextant.toml"
    tables = tomllib.loads(config.read_text())
    bus = from_table(BusConfig, tables["bus"], "[bus]")
    router = load_router_config(config)
    bus.to_zenoh(), router.to_zenoh()  # Zenoh accepts every key
    assert bus.mode == "client" and router.mode == "router"
    if role == "robot":
        assert router.connect == ["tls/10.10.0.1:7447", "tls/10.20.0.1:7447"]
    else:
        subjects = router.zenoh["access_control"]["subjects"]
        assert {"r1", "r2"} <= {s["id"] for s in subjects}


def test_install_names_what_is_wrong(tmp_path: Path) -> None:
    done = sextant("deploy", "install", "--role", "robot", "--robot", "r1", "--root", str(tmp_path),
                   "--base", "tcp/10.0.0.1:7447", "--no-enable")  # fmt: skip
    assert done.returncode == 2 and "not a tls/ endpoint" in done.stderr


def test_deploy_examples_are_current() -> None:
    for rel, text in examples.example_files().items():
        path = examples.ROOT / rel
        assert path.exists() and path.read_text() == text, (
            f"{path} is stale: run `python -m sextant.deploy.examples`"
        )


def test_certs_refuse_a_directory_inside_the_repository() -> None:
    with pytest.raises(CommandError, match="Git work tree"):
        certs.init(ROOT / "pki-must-not-exist")
    assert not (ROOT / "pki-must-not-exist").exists()


def _notifications(sock: socket.socket, count: int, timeout_s: float) -> list[str]:
    sock.settimeout(timeout_s)
    return [sock.recv(256).decode() for _ in range(count)]


def test_a_service_tells_systemd_it_is_ready_and_feeds_the_watchdog(tmp_path: Path, write_config) -> None:
    env = {**os.environ, "NOTIFY_SOCKET": str(tmp_path / "notify"), "WATCHDOG_USEC": "1000000"}
    argv = [*SEXTANT, "run", "basestation", "--robot", "base", "--config", str(write_config())]
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock, (tmp_path / "log").open("w") as log:
        sock.bind(env["NOTIFY_SOCKET"])
        proc = subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT)
        try:
            assert _notifications(sock, 3, 30.0) == ["READY=1", "WATCHDOG=1", "WATCHDOG=1"]
            proc.terminate()
            assert "STOPPING=1" in _notifications(sock, 1, 10.0)
            assert proc.wait(timeout=15) == 0
        finally:
            proc.kill()
            proc.wait()


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd is not installed")
def test_a_robot_with_a_fallback_radio_gets_its_bridge_unit(pki: Path, tmp_path: Path) -> None:
    root = tmp_path / "root"
    done = sextant("deploy", "install", "--role", "robot", "--robot", "r1", "--root", str(root),
                   "--pki", str(pki), "--base", "tls/10.10.0.1:7447",
                   "--fallback", "tls/10.20.0.1:7449", "--fallback-interface", "mote0")  # fmt: skip
    assert done.returncode == 0, done.stderr
    unit_dir = root / units.UNIT_DIR
    assert verify(unit_dir, units.ROLE_SERVICES["robot"]) == ""
    bridge = (unit_dir / "sextant-mote.service").read_text()
    assert "deploy mote --config /etc/sextant/sextant.toml --robot ${SEXTANT_ROBOT}" in bridge
    for line in ("Type=notify", "WatchdogSec=30", "Restart=on-failure", "TimeoutStartSec=infinity",
                 "After=network-online.target sextant-router.service"):  # fmt: skip
        assert line in bridge
    target = (unit_dir / "sextant-robot.target").read_text()
    assert "sextant-mote.service" in target, "enabling the target would not start the bridge"
    assert (unit_dir / "multi-user.target.wants" / "sextant-robot.target").is_symlink()
    config = root / "etc" / "sextant" / "sextant.toml"
    local, remote = mote.load(config)
    assert remote.connect == ["tls/10.20.0.1:7449"] and local.connect == ["tcp/127.0.0.1:7447"]
    assert remote.zenoh["low_pass_filter"][0]["interfaces"] == ["mote0"]
    remote.to_zenoh()

    plain = tmp_path / "plain"
    done = sextant("deploy", "install", "--role", "robot", "--robot", "r1", "--root", str(plain),
                   "--base", "tls/10.10.0.1:7447", "--no-enable")  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert not (plain / units.UNIT_DIR / "sextant-mote.service").exists()
    assert "mote" not in (plain / units.UNIT_DIR / "sextant-robot.target").read_text()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--role", "base", "--robot", "base", "--fallback", "tls/10.20.0.1:7447"], "only a robot runs"),
        (["--role", "robot", "--robot", "r1", "--fallback", "tls/10.20.0.1:7447"], "interfaces: name"),
        (["--role", "robot", "--robot", "r1", "--fallback", "tcp/10.20.0.1:7447",
          "--fallback-interface", "mote0"], "'tcp/10.20.0.1:7447' is not a tls/ endpoint"),
    ],
)  # fmt: skip
def test_a_fallback_install_names_what_is_wrong(args: list[str], message: str, tmp_path: Path) -> None:
    done = sextant("deploy", "install", *args, "--root", str(tmp_path), "--no-enable")
    assert done.returncode == 2 and message in done.stderr, done.stderr
    assert not (tmp_path / units.UNIT_DIR / "sextant-mote.service").exists()


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd is not installed")
def test_a_base_with_a_fallback_radio_gets_a_router_for_it(pki: Path, tmp_path: Path) -> None:
    root = tmp_path / "root"
    done = sextant("deploy", "install", "--role", "base", "--robot", "base", "--root", str(root),
                   "--pki", str(pki), "--fleet", "r1", "--fallback-interface", "mote0")  # fmt: skip
    assert done.returncode == 0, done.stderr
    unit_dir = root / units.UNIT_DIR
    assert verify(unit_dir, units.ROLE_SERVICES["base"]) == ""
    unit = (unit_dir / "sextant-router-fallback.service").read_text()
    assert "deploy router --config /etc/sextant/sextant.toml --table fallback_router" in unit
    assert "After=network-online.target sextant-router.service" in unit
    assert "sextant-router-fallback.service" in (unit_dir / "sextant-base.target").read_text()
    config = root / "etc" / "sextant" / "sextant.toml"
    main, radio = load_router_config(config), load_router_config(config, "fallback_router")
    main.to_zenoh(), radio.to_zenoh()  # Zenoh accepts both
    assert main.zenoh["transport/link/tx/lease"] == 3000, "the main router keeps the short lease"
    assert "low_pass_filter" not in main.zenoh
    assert radio.zenoh["transport/link/tx/lease"] == 60_000
    assert radio.zenoh["low_pass_filter"][0]["interfaces"] == ["mote0"]
    assert radio.zenoh["access_control"] == main.zenoh["access_control"], "the same rules on the radio"
    assert radio.listen == ["tls/0.0.0.0:7449"] and radio.connect == ["tcp/127.0.0.1:7448"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--robot", "base"], "--robot 'base' is the base's identity"),
        (["--robot", "r1/x"], "--robot 'r1/x': a robot name is letters, digits"),
        (["--robot", "r1", "--services", "estimator,estimater"], "--services: unknown estimater; known: "),
        (["--robot", "r1", "--pki", "no-such-pki"], "no-such-pki: missing ca.pem, r1.pem, r1.key"),
    ],
)
def test_a_wrong_host_is_refused_before_anything_is_written(args: list[str], message: str, tmp_path: Path):
    root = tmp_path / "root"
    done = sextant("deploy", "install", "--role", "robot", *args, "--base", "tls/10.10.0.1:7447",
                   "--root", str(root), "--no-enable")  # fmt: skip
    assert done.returncode == 2 and message in done.stderr and "Traceback" not in done.stderr, done.stderr
    assert not root.exists()


def test_a_relative_root_is_installed_under_the_working_directory(pki: Path, tmp_path: Path) -> None:
    argv = [*SEXTANT, "deploy", "install", "--role", "robot", "--robot", "r1", "--root", "image",
            "--pki", str(pki), "--base", "tls/10.10.0.1:7447", "--no-enable"]  # fmt: skip
    done = subprocess.run(argv, capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    etc = tmp_path / "image" / "etc"
    assert (etc / "systemd" / "system" / "sextant-robot.target").is_file()
    assert (etc / "sextant" / "pki" / "r1.key").is_file()


def test_an_interpreter_under_a_home_directory_is_named(tmp_path: Path) -> None:
    """ProtectHome=yes hides /home, /root and /run/user: units running a venv whose python links into
    a home (pyenv) would not start."""
    linked = tmp_path / "venv-python"
    linked.symlink_to("/home/alice/.pyenv/versions/3.11.7/bin/python3.11")
    root = tmp_path / "image"
    done = sextant("deploy", "install", "--role", "robot", "--robot", "r1", "--root", str(root),
                   "--base", "tls/10.10.0.1:7447", "--python", str(linked), "--no-enable")  # fmt: skip
    assert done.returncode == 0, done.stderr  # an image: warned of, not refused
    assert f"--python {linked}: /home/alice/.pyenv/versions/3.11.7/bin/python3.11 is under /home" in (
        done.stderr
    )
    plain = tmp_path / "python3"
    plain.symlink_to("/usr/bin/python3")
    done = sextant("deploy", "install", "--role", "robot", "--robot", "r1", "--root", str(root),
                   "--base", "tls/10.10.0.1:7447", "--python", str(plain), "--no-enable")  # fmt: skip
    assert done.returncode == 0 and "ProtectHome" not in done.stderr, done.stderr


@pytest.mark.skipif(Path("/etc/sextant/pki/ca.pem").exists(), reason="this host has a deployed fleet CA")
def test_a_router_without_its_certificate_files_names_the_missing_one(tmp_path: Path) -> None:
    root = tmp_path / "root"
    done = sextant(
        "deploy",
        "install",
        "--role",
        "robot",
        "--robot",
        "r1",
        "--root",
        str(root),
        "--base",
        "tls/10.10.0.1:7447",
        "--no-enable",
    )  # no --pki: /etc/sextant/pki stays empty
    assert done.returncode == 0, done.stderr
    config = root / "etc" / "sextant" / "sextant.toml"
    done = sextant("deploy", "router", "--config", str(config))
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert f"{config} [router.zenoh] 'transport/link/tls/root_ca_certificate': /etc/sextant/pki/ca.pem" in (
        done.stderr
    )


@pytest.mark.parametrize("name", ["r1.local", "base", "_r1", "a/b"])
def test_certs_robot_refuses_a_name_no_robot_can_have(tmp_path: Path, name: str) -> None:
    directory = tmp_path / "fleet"
    assert sextant("certs", "--dir", str(directory), "init").returncode == 0
    before = sorted(directory.rglob("*"))
    done = sextant("certs", "--dir", str(directory), "robot", name)
    assert done.returncode != 0
    assert repr(name) in done.stderr and "Traceback" not in done.stderr
    assert sorted(directory.rglob("*")) == before  # refused before anything is written
