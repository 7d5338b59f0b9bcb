"""Operator accounts of the page: a file of salted scrypt hashes kept outside the repository, and sessions.

The accounts file is made with ``sextant operators add NAME --role operator|viewer`` (see
:mod:`sextant.services.ui.commands`), one account a line::

    # name role hash
    alice operator $scrypt$n=16384,r=8,p=1$<salt, base64>$<hash, base64>

Like the fleet's keys (``sextant certs``) it lives off the repository (``~/.local/share/sextant`` or
``/etc/sextant`` on the base) with mode 0600. Roles: a ``viewer`` sees the page, an ``operator`` may also
command robots. Sessions expire after a fixed time and after a time without use; an account removed
from the file, or whose role or password changed, loses its sessions at once. Passwords and session
tokens are never logged.

Sessions survive a restart of the page's service: they are kept in ``<accounts file>.sessions``
beside the accounts file (mode 0600, written atomically), which holds only a hash of each token and of
its account's password hash, with the session's wall-clock times, so the expiry holds across the
restart and a stolen file opens no session.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import json
import logging
import os
import re
import secrets
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

ROLES = ("viewer", "operator")
NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.@-]{0,62}$")
SCRYPT_N, SCRYPT_R, SCRYPT_P = 2**14, 8, 1
"""OWASP's minimum for scrypt (N=2^14, r=8, p=1): ~16 MB and a few tens of ms per login."""
MIN_PASSWORD_CHARS = 10
DEFAULT_ACCOUNTS = Path("~/.local/share/sextant/operators")
SESSIONS_SUFFIX = ".sessions"
SAVE_USE_EVERY_S = 60.0
"""A session's last use is written to the file at most this often (the idle time is kept to this)."""
log = logging.getLogger(__name__)


class AccountError(ValueError):
    """A bad accounts file or account; the message names the file, the line and what is wrong."""


@dataclass(frozen=True)
class Account:
    name: str
    role: str
    hash: str


def hash_password(password: str, salt: bytes | None = None) -> str:
    salt = salt if salt is not None else secrets.token_bytes(16)
    digest = _scrypt(password, salt, SCRYPT_N, SCRYPT_R, SCRYPT_P)
    b64 = base64.b64encode
    return f"$scrypt$n={SCRYPT_N},r={SCRYPT_R},p={SCRYPT_P}${b64(salt).decode()}${b64(digest).decode()}"


def _scrypt(password: str, salt: bytes, n: int, r: int, p: int) -> bytes:
    return hashlib.scrypt(password.encode(), salt=salt, n=n, r=r, p=p, maxmem=128 * r * (n + p + 2), dklen=32)


def _parse_hash(text: str) -> tuple[int, int, int, bytes, bytes]:
    parts = text.split("$")
    if len(parts) != 5 or parts[0] or parts[1] != "scrypt":
        raise ValueError("not a $scrypt$... hash (make it with `sextant operators add`)")
    params = dict(kv.split("=", 1) for kv in parts[2].split(",") if "=" in kv)
    try:
        n, r, p = int(params["n"]), int(params["r"]), int(params["p"])
        salt, digest = base64.b64decode(parts[3], validate=True), base64.b64decode(parts[4], validate=True)
    except (KeyError, ValueError) as exc:
        raise ValueError(f"bad scrypt parameters or base64: {exc}") from None
    if not (2 <= n <= 2**20 and n & (n - 1) == 0 and 1 <= r <= 32 and 1 <= p <= 16 and len(digest) == 32):
        raise ValueError("scrypt parameters out of range")
    return n, r, p, salt, digest


def verify_password(password: str, hashed: str) -> bool:
    n, r, p, salt, digest = _parse_hash(hashed)
    return hmac.compare_digest(_scrypt(password, salt, n, r, p), digest)


def check_password_strength(password: str) -> None:
    if len(password) < MIN_PASSWORD_CHARS:
        raise AccountError(f"password: at least {MIN_PASSWORD_CHARS} characters")


def parse_accounts(text: str, source: str) -> dict[str, Account]:
    accounts: dict[str, Account] = {}
    for number, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        where = f"{source}:{number}"
        fields = line.split()
        if len(fields) != 3:
            raise AccountError(f"{where}: expected 'name role hash', got {len(fields)} field(s)")
        name, role, hashed = fields
        if not NAME.match(name):
            raise AccountError(f"{where}: account name {name!r}: letters, digits, '_', '.', '@', '-'")
        if role not in ROLES:
            raise AccountError(f"{where}: account {name!r}: role {role!r} is not one of {', '.join(ROLES)}")
        if name in accounts:
            raise AccountError(f"{where}: account {name!r} appears twice")
        try:
            _parse_hash(hashed)
        except ValueError as exc:
            raise AccountError(f"{where}: account {name!r}: {exc}") from None
        accounts[name] = Account(name, role, hashed)
    return accounts


def format_accounts(accounts: dict[str, Account]) -> str:
    lines = ["# Sextant operator accounts: name role scrypt-hash (`sextant operators add`). Keep private."]
    lines += [f"{a.name} {a.role} {a.hash}" for a in sorted(accounts.values(), key=lambda a: a.name)]
    return "\n".join(lines) + "\n"


def read_accounts(path: Path) -> dict[str, Account]:
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise AccountError(
            f"{path}: accounts file not found (make it with `sextant operators add`)"
        ) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise AccountError(f"{path}: cannot read the accounts file: {exc}") from None
    return parse_accounts(text, str(path))


def write_accounts(path: Path, accounts: dict[str, Account]) -> None:
    """Atomically, mode 0600 from the start (the hashes are secrets too)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_CREAT | os.O_WRONLY | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(format_accounts(accounts))
    os.replace(tmp, path)


@dataclass
class Session:
    user: str
    role: str
    account_hash: str
    """A digest of the account's password hash when the session began (:func:`account_digest`)."""
    created_s: float
    last_used_s: float
    saved_use_s: float = 0.0
    """The last use as written to the sessions file."""

    @property
    def may_command(self) -> bool:
        return self.role == "operator"


@dataclass
class Sessions:
    """Login sessions by token, against an accounts file re-read when it changes, kept in
    ``<path>.sessions`` when ``persist``. ``clock`` is wall-clock time (the expiry outlives a restart)."""

    path: Path
    lifetime_s: float = 8 * 3600.0
    idle_s: float = 1800.0
    clock: Callable[[], float] = time.time
    persist: bool = True
    accounts: dict[str, Account] = field(default_factory=dict)
    _sessions: dict[str, Session] = field(default_factory=dict)
    _mtime_ns: int | None = -1
    _dummy_hash: str = field(default_factory=lambda: hash_password(secrets.token_urlsafe(16)))
    _lock: threading.Lock = field(default_factory=threading.RLock)
    _loaded: bool = False

    @property
    def store(self) -> Path:
        """The sessions file, beside the accounts file."""
        return self.path.with_name(self.path.name + SESSIONS_SUFFIX)

    def reload(self) -> None:
        """Re-read the accounts file if it changed. A missing or bad file leaves no account at all
        (fail closed: nobody logs in, every session ends) and raises :class:`AccountError`."""
        try:
            mtime_ns: int | None = self.path.stat().st_mtime_ns
        except OSError:
            mtime_ns = None
        if mtime_ns == self._mtime_ns:
            return
        with self._lock:
            self.accounts, self._mtime_ns = {}, mtime_ns
        accounts = read_accounts(self.path)
        with self._lock:
            self.accounts = accounts
            if self.persist and not self._loaded:
                self._loaded = True
                self._sessions = {**load_sessions(self.store), **self._sessions}
                self._drop_invalid()

    def _drop_invalid(self) -> None:
        dead = [key for key, s in self._sessions.items() if not self.valid(s)]
        for key in dead:
            del self._sessions[key]
        if dead:
            self.save()

    def save(self) -> None:
        """Write the sessions file (atomically, mode 0600); a failure is logged, not raised."""
        if not self.persist:
            return
        with self._lock:
            for s in self._sessions.values():
                s.saved_use_s = s.last_used_s
            try:
                save_sessions(self.store, self._sessions)
            except OSError as exc:
                log.error("%s: cannot write the sessions file: %s", self.store, exc)

    def _now(self) -> float:
        return self.clock()

    def login(self, name: str, password: str) -> tuple[str, Session] | None:
        account = self.accounts.get(name)
        # An unknown name costs the same scrypt as a known one: no timing hint of which names exist.
        ok = verify_password(password, account.hash if account else self._dummy_hash)
        if account is None or not ok:
            return None
        now = self._now()
        token = secrets.token_urlsafe(32)
        session = Session(account.name, account.role, account_digest(account.hash), now, now)
        with self._lock:
            self._sessions[_key(token)] = session
            self.save()
        return token, session

    def get(self, token: str | None) -> Session | None:
        """The live session of ``token`` (its idle clock restarted), or None; expired ones are dropped."""
        if not token:
            return None
        key = _key(token)
        with self._lock:
            session = self._sessions.get(key)
            if session is None:
                return None
            if not self.valid(session):
                del self._sessions[key]
                self.save()
                return None
            session.last_used_s = self._now()
            if session.last_used_s - session.saved_use_s >= SAVE_USE_EVERY_S:
                self.save()
            return session

    def valid(self, session: Session) -> bool:
        now = self._now()
        account = self.accounts.get(session.user)
        return (
            account is not None
            and hmac.compare_digest(account_digest(account.hash), session.account_hash)
            and account.role == session.role
            and now - session.created_s < self.lifetime_s
            and now - session.last_used_s < self.idle_s
        )

    def logout(self, token: str | None) -> None:
        if token:
            with self._lock:
                if self._sessions.pop(_key(token), None) is not None:
                    self.save()


def _key(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def account_digest(password_hash: str) -> str:
    """What a session keeps of its account's password hash: enough to notice a change, no more."""
    return hashlib.sha256(b"sextant-session:" + password_hash.encode()).hexdigest()


def save_sessions(path: Path, sessions: dict[str, Session]) -> None:
    rows = [
        {"key": key, "user": s.user, "role": s.role, "account": s.account_hash,
         "created_s": s.created_s, "last_used_s": s.last_used_s}
        for key, s in sessions.items()
    ]  # fmt: skip
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    fd = os.open(tmp, os.O_CREAT | os.O_WRONLY | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        json.dump({"sessions": rows}, f)
    os.replace(tmp, path)


def load_sessions(path: Path) -> dict[str, Session]:
    """The sessions of the file (none if it is missing); a bad or readable-by-others file is logged,
    naming the file and what is wrong, and gives no session (fail closed)."""
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        return {}
    except OSError as exc:
        log.error("%s: cannot read the sessions file: %s", path, exc)
        return {}
    if mode & 0o077:
        log.error("%s: the sessions file is open to others (mode %o): ignored", path, mode & 0o777)
        return {}
    out: dict[str, Session] = {}
    try:
        rows = json.loads(path.read_text())["sessions"]
        for i, row in enumerate(rows):
            key, user, role, digest = (str(row[k]) for k in ("key", "user", "role", "account"))
            created, used = float(row["created_s"]), float(row["last_used_s"])
            if not re.fullmatch(r"[0-9a-f]{64}", key) or role not in ROLES:
                raise ValueError(f"session {i}: bad key or role {role!r}")
            out[key] = Session(user, role, digest, created, used, used)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        log.error("%s: bad sessions file, no session kept: %s", path, exc)
        return {}
    return out


@dataclass
class Throttle:
    """At most ``attempts`` failed logins per client address within ``window_s``."""

    attempts: int = 5
    window_s: float = 60.0
    clock: Callable[[], float] = time.monotonic
    _failures: dict[str, deque[float]] = field(default_factory=dict)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def wait_s(self, client: str) -> float:
        now = self.clock()
        with self._lock:
            fails = self._failures.get(client)
            while fails and now - fails[0] >= self.window_s:
                fails.popleft()
            if not fails:
                self._failures.pop(client, None)  # forget quiet clients: the table stays small
                return 0.0
            return 0.0 if len(fails) < self.attempts else self.window_s - (now - fails[0])

    def failed(self, client: str) -> None:
        with self._lock:
            self._failures.setdefault(client, deque()).append(self.clock())
