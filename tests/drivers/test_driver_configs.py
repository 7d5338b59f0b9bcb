"""The drivers' TOML tables: the example file loads, and wrong values are named clearly."""

from __future__ import annotations

import pytest

from sextant.drivers.camera import CameraConfig
from sextant.drivers.co2 import Co2Config
from sextant.drivers.gyro import GyroConfig
from sextant.drivers.p2os import BaseConfig
from sextant.drivers.printer import PrinterConfig
from sextant.drivers.sick import LaserConfig
from sextant.drivers.sms import SmsConfig
from sextant.drivers.wifi import WifiConfig
from sextant.services.bus.config import ConfigError, from_table, load_toml
from tests.conftest import ROOT

TABLES = {"laser": LaserConfig, "base": BaseConfig, "gyro": GyroConfig, "printer": PrinterConfig,
          "co2": Co2Config, "wifi": WifiConfig, "camera": CameraConfig, "sms": SmsConfig}  # fmt: skip

NOT_DEFAULTS = {("sms", "numbers")}
"""Keys the example sets to something else than the default (which for these is not usable)."""


def test_the_example_configuration_loads_and_matches_the_defaults_it_claims():
    tables = load_toml(ROOT / "deploy" / "robot-drivers.example.toml")
    for name, cls in TABLES.items():
        config = from_table(cls, tables[name], f"example [{name}]")
        default = cls()
        for key, value in tables[name].items():
            if key != "serial" and (name, key) not in NOT_DEFAULTS:
                assert getattr(config, key) == getattr(default, key) == value, f"[{name}] {key}"
    assert from_table(GyroConfig, tables["gyro"], "gyro").serial.baud == 38400


@pytest.mark.parametrize(
    ("cls", "table", "message"),
    [
        (LaserConfig, {"session_baud": 57600}, r"\[laser\]: session_baud: 57600 is not one of"),
        (LaserConfig, {"resolution_deg": 0.25}, r"180 with resolution_deg 0.25: the LMS 2xx offers"),
        (LaserConfig, {"serial": {"prot": "/dev/ttyS0"}}, r"\[laser\].serial: unknown key 'prot'"),
        (BaseConfig, {"front_bumpers": 9}, r"front_bumpers: a bumper has 0 to 7 segments"),
        (BaseConfig, {"command": "vel3"}, r"command: 'vel3' is not one of"),
        (
            GyroConfig,
            {"output": "increment", "units": "deg_per_s"},
            r"units: 'deg_per_s' is not an angle unit",
        ),
        (PrinterConfig, {"trigger_line": "cts"}, r"trigger_line: 'cts' is not one of 'rts', 'dtr'"),
        (PrinterConfig, {"ack_byte": 300}, r"ack_byte: 300 is not a byte"),
    ],
)
def test_wrong_values_are_named(cls, table, message):
    name = next(k for k, v in TABLES.items() if v is cls)
    with pytest.raises(ConfigError, match=message):
        from_table(cls, table, f"cfg.toml [{name}]")
