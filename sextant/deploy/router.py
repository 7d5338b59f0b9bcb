"""``sextant deploy router``: a Zenoh router process (the base's, or a robot's local one) under systemd.

It opens a session from the ``[router]`` table of the configuration (a
:class:`~sextant.services.bus.session.BusConfig`, normally ``mode = "router"``; ``--table`` names another,
such as the base's ``[fallback_router]``), tells systemd it is ready, feeds the watchdog, and stops
cleanly on SIGTERM.
"""

from __future__ import annotations

import logging
import signal
import threading
from dataclasses import replace
from pathlib import Path

import zenoh

from sextant.services.bus import watchdog
from sextant.services.bus.config import ConfigError, from_table, load_toml
from sextant.services.bus.session import BusConfig

log = logging.getLogger(__name__)

TLS_FILE_KEYS = tuple(f"transport/link/tls/{name}" for name in
                      ("root_ca_certificate", "listen_certificate", "listen_private_key",
                       "connect_certificate", "connect_private_key"))  # fmt: skip
"""Zenoh settings that name a file."""
WATCHDOG_IDLE_S = 5.0
"""How often the router says it is alive when systemd's watchdog does not ask for more."""


def load_router_config(path: Path, table: str = "router") -> BusConfig:
    """The ``[<table>]`` of ``path``; a router that would connect and listen nowhere is an error."""
    tables = load_toml(path)
    if table not in tables:
        raise ConfigError(f"{path}: no [{table}] table (see `sextant deploy install`)")
    config = from_table(BusConfig, tables[table], f"{path} [{table}]")
    if config.mode == "embedded":
        raise ConfigError(f"{path} [{table}].mode: a router needs mode 'router' (or 'peer'), not 'embedded'")
    if not config.listen and not config.connect:
        raise ConfigError(f"{path} [{table}]: neither listen nor connect endpoints are given")
    return config


def run_router(config: BusConfig, stop: threading.Event, fail_fast: bool = False) -> None:
    """Run until ``stop``. ``fail_fast``: fail at open if a listen endpoint cannot be bound."""
    if fail_fast:
        config = replace(config, zenoh={"listen/exit_on_failure": True, **config.zenoh})
    with zenoh.open(config.to_zenoh()) as session:
        log.info("router %s up: listen %s, connect %s", session.info.zid(), config.listen, config.connect)
        watchdog.notify("READY=1")
        period_s = watchdog.limit_period(WATCHDOG_IDLE_S)
        while not stop.wait(period_s):
            watchdog.notify("WATCHDOG=1")
        watchdog.notify("STOPPING=1")
    log.info("router stopped")


def check_tls_files(config: BusConfig, where: str) -> None:
    """Zenoh would start without the certificate files its settings name, and fail each TLS link quietly."""
    for key, value in config.zenoh.items():
        if key.startswith(TLS_FILE_KEYS) and isinstance(value, str) and not Path(value).is_file():
            raise ConfigError(
                f"{where} {key!r}: {value} does not exist (`sextant deploy install --pki` copies it)"
            )


def main(config_path: Path, table: str = "router") -> int:
    config = load_router_config(config_path, table)
    check_tls_files(config, f"{config_path} [{table}.zenoh]")
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    run_router(config, stop, fail_fast=True)
    return 0
