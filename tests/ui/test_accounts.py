"""Operator accounts: the file of salted hashes, its command, sessions that expire and are revoked."""

from __future__ import annotations

import stat
import subprocess
import sys
from pathlib import Path

import pytest

from sextant.services.ui import accounts as acc

PASSWORD = "hall-c-2003-night"


class Clock:
    """A settable monotonic clock, so expiry is tested without sleeping."""

    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def _operators(*args: str, stdin: str = "") -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "sextant", "operators", *args], input=stdin, capture_output=True, text=True
    )


def test_a_hash_verifies_its_password_only_and_is_salted():
    first, second = acc.hash_password(PASSWORD), acc.hash_password(PASSWORD)
    assert first != second  # salted
    assert PASSWORD not in first
    assert acc.verify_password(PASSWORD, first) and acc.verify_password(PASSWORD, second)
    assert not acc.verify_password(PASSWORD + "x", first)


@pytest.mark.parametrize(
    ("line", "error"),
    [
        ("alice operator", "expected 'name role hash', got 2 field(s)"),
        ("alice admin $scrypt$n=16384,r=8,p=1$AAAA$AAAA", "role 'admin' is not one of viewer, operator"),
        ("al/ice viewer $scrypt$n=16384,r=8,p=1$AAAA$AAAA", "account name 'al/ice'"),
        ("alice viewer plaintext-password", "not a $scrypt$... hash"),
        ("alice viewer $scrypt$n=3,r=8,p=1$AAAA$AAAA", "account 'alice'"),
    ],
)
def test_a_bad_accounts_line_is_named_with_its_line(line: str, error: str):
    good = f"bob viewer {acc.hash_password(PASSWORD)}"
    with pytest.raises(acc.AccountError) as exc:
        acc.parse_accounts(f"# accounts\n{good}\n{line}\n", "ops.txt")
    assert str(exc.value).startswith("ops.txt:3: ") and error in str(exc.value)


def test_a_duplicate_account_is_refused():
    line = f"bob viewer {acc.hash_password(PASSWORD)}"
    with pytest.raises(acc.AccountError, match="ops:2: account 'bob' appears twice"):
        acc.parse_accounts(f"{line}\n{line}\n", "ops")


def _sessions(tmp_path: Path, clock: Clock, role: str = "operator") -> acc.Sessions:
    path = tmp_path / "ops"
    acc.write_accounts(path, {"alice": acc.Account("alice", role, acc.hash_password(PASSWORD))})
    sessions = acc.Sessions(path, lifetime_s=3600.0, idle_s=600.0, clock=clock)
    sessions.reload()
    return sessions


def test_sessions_end_after_idle_time_and_after_their_lifetime(tmp_path: Path):
    clock = Clock()
    sessions = _sessions(tmp_path, clock)
    assert sessions.login("alice", "wrong password") is None
    assert sessions.login("nobody", PASSWORD) is None
    found = sessions.login("alice", PASSWORD)
    assert found is not None
    token, session = found
    assert session.may_command and sessions.get(token) is session
    clock.t += 599.0
    assert sessions.get(token) is session  # used: the idle clock restarts
    clock.t += 601.0
    assert sessions.get(token) is None  # idle too long
    token = sessions.login("alice", PASSWORD)[0]  # type: ignore[index]
    for _ in range(7):  # in use every 9 minutes, still ends after the hour
        clock.t += 540.0
        alive = sessions.get(token)
    assert alive is None
    assert sessions.get("made-up-token") is None and sessions.get(None) is None


def test_removing_an_account_or_changing_its_role_ends_its_sessions(tmp_path: Path):
    sessions = _sessions(tmp_path, Clock())
    token = sessions.login("alice", PASSWORD)[0]  # type: ignore[index]
    acc.write_accounts(sessions.path, {"alice": acc.Account("alice", "viewer", acc.hash_password(PASSWORD))})
    sessions.reload()
    assert sessions.get(token) is None
    token = sessions.login("alice", PASSWORD)[0]  # type: ignore[index]
    assert sessions.get(token).role == "viewer"  # type: ignore[union-attr]
    sessions.path.write_text("alice viewer not-a-hash\n")
    with pytest.raises(acc.AccountError, match="not a \\$scrypt"):
        sessions.reload()
    assert sessions.get(token) is None and sessions.login("alice", PASSWORD) is None  # fails closed


def test_failed_logins_are_throttled_per_client():
    clock = Clock()
    throttle = acc.Throttle(attempts=3, window_s=60.0, clock=clock)
    for _ in range(3):
        assert throttle.wait_s("10.0.0.5") == 0.0
        throttle.failed("10.0.0.5")
        clock.t += 1.0
    assert throttle.wait_s("10.0.0.5") == pytest.approx(57.0)
    assert throttle.wait_s("10.0.0.6") == 0.0
    clock.t += 58.0
    assert throttle.wait_s("10.0.0.5") == 0.0


def test_the_operators_command_writes_a_private_file_of_hashes(tmp_path: Path):
    path = tmp_path / "private" / "operators"
    file = ("--file", str(path))
    done = _operators(*file, "add", "alice", "--role", "operator", "--password-stdin", stdin=PASSWORD)
    assert done.returncode == 0, done.stderr
    assert _operators(*file, "add", "bob", "--password-stdin", stdin=PASSWORD + "2").returncode == 0
    text = path.read_text()
    assert PASSWORD not in text and PASSWORD not in done.stdout + done.stderr
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    accounts = acc.read_accounts(path)
    assert {a.name: a.role for a in accounts.values()} == {"alice": "operator", "bob": "viewer"}
    assert acc.verify_password(PASSWORD, accounts["alice"].hash)
    assert _operators("--file", str(path), "list").stdout.split() == ["alice", "operator", "bob", "viewer"]
    assert _operators("--file", str(path), "remove", "bob").returncode == 0
    assert list(acc.read_accounts(path)) == ["alice"]
    missing = _operators("--file", str(path), "remove", "bob")
    assert missing.returncode == 2 and "no account 'bob'" in missing.stderr
    nowhere = _operators("--file", str(tmp_path / "nowhere"), "list")
    assert nowhere.returncode == 2 and "no accounts file" in nowhere.stderr and not nowhere.stdout


def test_the_operators_command_refuses_a_repository_and_a_short_password(tmp_path: Path):
    (tmp_path / "repo" / ".git").mkdir(parents=True)
    in_repo = str(tmp_path / "repo" / "ops")
    inside = _operators("--file", in_repo, "add", "a", "--password-stdin", stdin=PASSWORD)
    assert inside.returncode == 2 and "inside the Git work tree" in inside.stderr
    assert not (tmp_path / "repo" / "ops").exists()
    short = _operators("--file", str(tmp_path / "ops"), "add", "a", "--password-stdin", stdin="short")
    assert short.returncode == 2 and "at least 10 characters" in short.stderr


def _restarted(tmp_path: Path, clock: Clock) -> acc.Sessions:
    """The service started again on the same accounts file."""
    sessions = acc.Sessions(tmp_path / "ops", lifetime_s=3600.0, idle_s=600.0, clock=clock)
    sessions.reload()
    return sessions


def test_sessions_survive_a_restart_kept_as_hashes_in_a_private_file(tmp_path: Path):
    clock = Clock()
    first = _sessions(tmp_path, clock)
    token, _ = first.login("alice", PASSWORD)  # type: ignore[misc]
    gone = first.login("alice", PASSWORD)[0]  # type: ignore[index]
    first.logout(gone)
    store = tmp_path / "ops.sessions"
    assert stat.S_IMODE(store.stat().st_mode) == 0o600
    text = store.read_text()
    assert token not in text and gone not in text and "$scrypt$" not in text  # hashes only
    clock.t += 300.0
    again = _restarted(tmp_path, clock)
    session = again.get(token)
    assert session is not None and session.user == "alice" and session.may_command
    assert again.get(gone) is None  # logged out before the restart
    clock.t += 3300.0  # the lifetime counts from the first login, not from the restart
    assert _restarted(tmp_path, clock).get(token) is None


def test_a_session_kept_over_a_restart_ends_when_its_password_changed(tmp_path: Path):
    clock = Clock()
    token = _sessions(tmp_path, clock).login("alice", PASSWORD)[0]  # type: ignore[index]
    acc.write_accounts(
        tmp_path / "ops", {"alice": acc.Account("alice", "operator", acc.hash_password("x" * 12))}
    )
    assert _restarted(tmp_path, clock).get(token) is None


@pytest.mark.parametrize(
    ("content", "mode", "error"),
    [
        ('{"sessions": [{"key": "x"}]}', 0o600, "bad sessions file, no session kept"),
        ("not json", 0o600, "bad sessions file, no session kept"),
        (None, 0o644, "open to others (mode 644): ignored"),  # the good file, readable by all
    ],
)
def test_a_bad_or_open_sessions_file_gives_no_session_and_says_why(
    tmp_path: Path, caplog: pytest.LogCaptureFixture, content: str | None, mode: int, error: str
):
    clock = Clock()
    token = _sessions(tmp_path, clock).login("alice", PASSWORD)[0]  # type: ignore[index]
    store = tmp_path / "ops.sessions"
    if content is not None:
        store.write_text(content)
    store.chmod(mode)
    with caplog.at_level("ERROR"):
        assert _restarted(tmp_path, clock).get(token) is None
    assert f"{store}: " in caplog.text and error in caplog.text
