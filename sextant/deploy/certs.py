"""The fleet's certificates, made with the ``openssl`` command line: a CA, then one certificate per host.

Every certificate's common name is its host's identity (``r1``, ``base``): the base router's access
control names its subjects by it. Keys are EC P-256, written with mode 0600 in a directory of mode 0700,
and never printed or logged. The CA key signs new robots; keep the directory off the robots (a robot
gets only ``ca.pem`` and its own pair, see ``sextant deploy install --pki``) and out of any repository:
:func:`init` refuses a directory inside a Git work tree.
"""

from __future__ import annotations

import ipaddress
import os
import re
import secrets
import shutil
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from sextant.errors import CommandError
from sextant.paths import inside_git_tree

CA_NAME = "ca"
CA_COMMON_NAME = "sextant-fleet-ca"
NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,62}$")


@dataclass
class CertPlan:
    """One host certificate: common name, extra names the host is reached by, validity."""

    name: str
    hosts: list[str] = field(default_factory=list)
    """DNS names and IP addresses other hosts connect to (the base's, for robots to verify)."""
    days: int = 825

    def validate(self) -> None:
        if not NAME.match(self.name) or self.name == CA_NAME:
            raise CommandError(
                f"certificate name {self.name!r}: use letters, digits, '.', '_' or '-' (not 'ca')"
            )
        if self.days <= 0:
            raise CommandError(f"days: {self.days} must be positive")

    def subject_alt_names(self) -> str:
        names = []
        for host in dict.fromkeys([self.name, *self.hosts]):
            try:
                names.append(f"IP:{ipaddress.ip_address(host)}")
            except ValueError:
                names.append(f"DNS:{host}")
        return ",".join(names)


def _openssl(*args: str) -> None:
    exe = shutil.which("openssl")
    if exe is None:
        raise CommandError("the openssl command is not installed (apt-get install openssl)")
    done = subprocess.run([exe, *args], capture_output=True, text=True)
    if done.returncode != 0:
        raise CommandError(f"openssl {args[0]} failed: {done.stderr.strip().splitlines()[-1:]}")


def _private_dir(directory: Path, allow_in_repository: bool) -> Path:
    directory = directory.expanduser().resolve()
    repo = inside_git_tree(directory)
    if repo is not None and not allow_in_repository:
        raise CommandError(
            f"{directory} is inside the Git work tree {repo}: keys must not go into a repository"
        )
    directory.mkdir(parents=True, exist_ok=True)
    directory.chmod(0o700)
    return directory


def _ec_key(path: Path) -> None:
    os.close(os.open(path, os.O_CREAT | os.O_WRONLY | os.O_TRUNC, 0o600))  # private before it holds a key
    path.chmod(0o600)
    _openssl("genpkey", "-algorithm", "EC", "-pkeyopt", "ec_paramgen_curve:P-256", "-out", str(path))
    path.chmod(0o600)


def init(directory: Path, days: int = 3650, allow_in_repository: bool = False) -> Path:
    """Make the fleet CA (``ca.pem``, ``ca.key``) in ``directory``; an existing CA is never replaced."""
    directory = _private_dir(directory, allow_in_repository)
    cert, key = directory / f"{CA_NAME}.pem", directory / f"{CA_NAME}.key"
    if cert.exists() or key.exists():
        raise CommandError(f"{directory} already holds a fleet CA; remove it first to make a new one")
    _ec_key(key)
    _openssl(
        "req", "-x509", "-new", "-key", str(key), "-out", str(cert), "-days", str(days),
        "-subj", f"/CN={CA_COMMON_NAME}", "-sha256",
        "-addext", "basicConstraints=critical,CA:TRUE,pathlen:0",
        "-addext", "keyUsage=critical,keyCertSign,cRLSign",
    )  # fmt: skip
    return cert


def issue(directory: Path, plan: CertPlan, allow_in_repository: bool = False) -> tuple[Path, Path]:
    """Make ``<name>.pem`` and ``<name>.key`` signed by the CA in ``directory``; returns their paths."""
    plan.validate()
    directory = _private_dir(directory, allow_in_repository)
    ca_cert, ca_key = directory / f"{CA_NAME}.pem", directory / f"{CA_NAME}.key"
    if not ca_key.exists():
        raise CommandError(f"{directory} holds no fleet CA: run `sextant certs init --dir {directory}` first")
    cert, key = directory / f"{plan.name}.pem", directory / f"{plan.name}.key"
    _ec_key(key)
    with tempfile.TemporaryDirectory(prefix="sextant-csr-") as tmp:
        csr, ext = Path(tmp) / "host.csr", Path(tmp) / "host.ext"
        ext.write_text(
            "basicConstraints=critical,CA:FALSE\n"
            "keyUsage=critical,digitalSignature,keyEncipherment\n"
            "extendedKeyUsage=serverAuth,clientAuth\n"
            f"subjectAltName={plan.subject_alt_names()}\n"
        )
        _openssl("req", "-new", "-key", str(key), "-out", str(csr), "-subj", f"/CN={plan.name}")
        _openssl(
            "x509", "-req", "-in", str(csr), "-CA", str(ca_cert), "-CAkey", str(ca_key),
            "-set_serial", str(secrets.randbits(63)), "-days", str(plan.days), "-sha256",
            "-extfile", str(ext), "-out", str(cert),
        )  # fmt: skip
    os.chmod(cert, 0o644)
    return cert, key


def _host_files(name: str) -> list[tuple[str, int]]:
    """The files a host gets (name, mode): the fleet CA's certificate and its own pair."""
    return [(f"{CA_NAME}.pem", 0o644), (f"{name}.pem", 0o644), (f"{name}.key", 0o600)]


def check_host_pki(source: Path, name: str) -> None:
    """Refuse a ``source`` that lacks ``ca.pem`` or ``<name>``'s pair, naming what is missing."""
    missing = [n for n, _ in _host_files(name) if not (source / n).is_file()]
    if missing:
        raise CommandError(f"{source}: missing {', '.join(missing)} (run `sextant certs` for {name!r})")


def copy_host_pki(source: Path, name: str, target: Path, owner: tuple[int, int] | None = None) -> list[Path]:
    """Copy ``ca.pem`` and ``<name>``'s pair (not the CA key) from ``source`` to ``target``; ``owner``
    (uid, gid): the user the services run as, who must read the key (still mode 0600)."""
    files = _host_files(name)
    check_host_pki(source, name)
    target.mkdir(parents=True, exist_ok=True)
    target.chmod(0o700)
    copied = []
    for file_name, mode in files:
        dest = target / file_name
        shutil.copyfile(source / file_name, dest)
        dest.chmod(mode)
        copied.append(dest)
    if owner is not None:
        for path in [target, *copied]:
            os.chown(path, *owner)
    return copied
