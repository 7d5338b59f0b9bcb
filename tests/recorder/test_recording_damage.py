"""Damaged recordings: truncated at any byte or overwritten in the middle, a file gives back exactly the
messages before the damage, in order, and then one RecordingDamaged naming the file and the byte."""

from __future__ import annotations

import random
from pathlib import Path

import pytest

from sextant.services.recorder import RecordedMessage, RecordingDamaged, read_recording, recording_info
from tests.recorder.samples import in_log_time_order, write_sample

COUNT = 240
CHUNK_SIZE_BYTES = 1500


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> tuple[bytes, list[RecordedMessage]]:
    path = tmp_path_factory.mktemp("damage") / "good.mcap"
    written = write_sample(path, COUNT, seed=7, chunk_size_bytes=CHUNK_SIZE_BYTES, foxglove_companions=False)
    return path.read_bytes(), [w.expected for w in written]


def read_damaged(path: Path) -> tuple[list[RecordedMessage], RecordingDamaged | None]:
    """Everything read_recording yields, and the damage it reports at the end (nothing else may escape)."""
    got: list[RecordedMessage] = []
    try:
        got.extend(read_recording(path))
    except RecordingDamaged as damage:
        return got, damage
    return got, None


def assert_prefix_in_order(got: list[RecordedMessage], written: list[RecordedMessage]) -> None:
    """What was read is the first len(got) messages written, in log-time order."""
    assert got == in_log_time_order(written[: len(got)])


def cut_offsets(size: int) -> list[int]:
    return sorted({*range(0, 150), *range(150, size - 150, 71), *range(size - 150, size)})


def test_truncation_at_any_byte_yields_the_prefix_then_the_damage(tmp_path: Path, recording) -> None:
    data, written = recording
    path = tmp_path / "cut.mcap"
    counts = []
    for cut in cut_offsets(len(data)):
        path.write_bytes(data[:cut])
        got, damage = read_damaged(path)
        assert damage is not None, f"cut at {cut} not reported"
        assert damage.path == str(path) and 0 <= damage.offset_bytes <= cut
        assert str(damage).startswith(f"{path}: damaged at byte {damage.offset_bytes}: ")
        assert damage.messages_readable == len(got)
        assert_prefix_in_order(got, written)
        counts.append(len(got))
    assert counts == sorted(counts), "a longer prefix of the file never gives fewer messages"
    assert counts[0] == 0 and counts[-1] == COUNT  # cut inside the summary: every message is still there
    assert len(set(counts)) > 20  # every chunk boundary shows up


def test_overwritten_bytes_yield_the_messages_before_them_and_are_always_reported(
    tmp_path: Path, recording
) -> None:
    data, written = recording
    rng = random.Random(3)
    path = tmp_path / "overwritten.mcap"
    for trial in range(400):
        offset = rng.randrange(len(data))
        length = rng.randint(1, 16)
        damaged = bytearray(data)
        for i in range(offset, min(offset + length, len(data))):
            damaged[i] ^= rng.randint(1, 255)  # every byte really changes
        path.write_bytes(damaged)
        got, damage = read_damaged(path)
        assert damage is not None, f"trial {trial}: {length} bytes at {offset} changed, not reported"
        assert f"damaged at byte {damage.offset_bytes}" in str(damage)
        assert_prefix_in_order(got, written)


def test_info_reports_the_damage_and_what_is_readable(tmp_path: Path, recording) -> None:
    data, _ = recording
    path = tmp_path / "half.mcap"
    path.write_bytes(data[: len(data) // 2])
    got, damage = read_damaged(path)

    info = recording_info(path)

    assert damage is not None and info.damage is not None
    assert (info.damage.offset_bytes, info.damage.reason) == (damage.offset_bytes, damage.reason)
    assert 0 < info.message_count == len(got) < COUNT
    assert sum(c.message_count for c in info.channels) == len(got)
    assert not info.has_summary and info.indexed_message_count is None


def test_damage_in_the_middle_of_a_closed_file_is_compared_with_its_index(tmp_path: Path, recording) -> None:
    data, _ = recording
    damaged = bytearray(data)
    middle = len(data) // 2
    damaged[middle : middle + 8] = b"\xff" * 8
    path = tmp_path / "middle.mcap"
    path.write_bytes(damaged)

    info = recording_info(path)

    # Found at the first record the damaged bytes break, which can begin inside them.
    assert info.damage is not None and info.damage.offset_bytes < middle + 8
    assert info.indexed_message_count == COUNT and 0 < info.message_count < COUNT


@pytest.mark.parametrize(
    ("content", "reason"),
    [(b"", "file ends at byte 0"), (b"hello, not a recording\n", "not an MCAP file")],
)
def test_a_file_that_is_not_a_recording_is_reported_at_byte_0(
    tmp_path: Path, content: bytes, reason: str
) -> None:
    path = tmp_path / "x.mcap"
    path.write_bytes(content)
    got, damage = read_damaged(path)
    assert got == [] and damage is not None
    assert damage.offset_bytes == 0 and reason in damage.reason


def test_a_missing_file_is_an_os_error(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        list(read_recording(tmp_path / "nope.mcap"))


def test_damage_in_a_message_index_is_found_at_that_index(tmp_path: Path, recording) -> None:
    """A chunk's message index (no CRC of its own) is checked against the chunk it follows."""
    data, _ = recording
    offset, indexes = 8, []  # after the leading magic: opcode (1), length (8), body
    while data[offset] != 0x0F:  # up to DataEnd
        length = int.from_bytes(data[offset + 1 : offset + 9], "little")
        if data[offset] == 0x07:  # MessageIndex
            indexes.append((offset, length))
        offset += 9 + length
    at, length = indexes[len(indexes) // 2]
    damaged = bytearray(data)
    damaged[at + 9 + length - 8 : at + 9 + length] = b"\xff" * 8  # the last entry's chunk offset
    path = tmp_path / "index.mcap"
    path.write_bytes(damaged)

    info = recording_info(path)

    assert info.damage is not None and info.damage.offset_bytes == at
    assert "message index of channel" in info.damage.reason
