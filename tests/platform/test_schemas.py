"""The committed generated code matches the .proto files, and every message starts with its header."""

from __future__ import annotations

from pathlib import Path

from sextant import schemas
from sextant.schemas.generate import SCHEMA_DIR, generate, proto_files


def test_regenerating_the_schemas_changes_nothing(tmp_path: Path):
    generate(tmp_path)
    out = tmp_path / "sextant" / "schemas"
    generated = sorted(p.name for p in out.iterdir())
    committed = sorted(p.name for p in SCHEMA_DIR.iterdir() if p.name.endswith(("_pb2.py", "_pb2.pyi")))
    assert generated == committed
    for name in generated:
        assert (out / name).read_text() == (SCHEMA_DIR / name).read_text(), f"{name} is stale: make schemas"


def test_every_top_level_message_starts_with_header_and_package_is_v1():
    sub_messages = {
        "sextant.v1.Header",
        "sextant.v1.Point3",
        "sextant.v1.WifiObservation",
        "sextant.v1.PoseHypothesis",
    }
    for name, cls in schemas.MESSAGE_TYPES.items():
        assert name.startswith("sextant.v1.")
        if name in sub_messages:
            continue
        first = cls.DESCRIPTOR.fields_by_number[1]
        assert first.name == "header" and first.message_type.full_name == "sextant.v1.Header", name
    assert len(proto_files()) >= 5
