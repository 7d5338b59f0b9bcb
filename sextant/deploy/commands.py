"""``sextant deploy install|router|mote`` and ``sextant certs init|robot|base``.

``deploy install`` writes a host's systemd units, its configuration (``/etc/sextant/sextant.toml``, kept
if it exists) and identity (``/etc/sextant/sextant.env``), copies its certificates, and enables the
role's target; a robot given ``--fallback`` (the base over the fallback radio) also gets the bridge's
unit (``sextant-mote.service``, wanted by the target) and a ``[mote]`` table, a base given
``--fallback-interface`` its router on that radio (``sextant-router-fallback.service``). ``--root DIR`` writes
under DIR instead of ``/`` (and enables with ``systemctl --root``), for images and tests.
"""

from __future__ import annotations

import argparse
import logging
import shutil
import subprocess
import sys
from pathlib import Path

from sextant.deploy import certs, fleet, mote, router, toml, units
from sextant.errors import CommandError
from sextant.services.bus import streams as st
from sextant.services.bus.config import ConfigError, from_table
from sextant.services.bus.shell import SERVICES

log = logging.getLogger(__name__)
DEFAULT_PKI = Path("~/.local/share/sextant/pki")
"""Where the operator's CA and host certificates live (never a repository)."""


def register(sub: argparse._SubParsersAction) -> None:
    _register_deploy(sub)
    _register_certs(sub)


def _register_deploy(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("deploy", help="install systemd units and Zenoh configs; run a host's router")
    deploy = p.add_subparsers(dest="deploy_command", required=True, metavar="ACTION")
    i = deploy.add_parser("install", help="write and enable the units of a robot or of the base")
    i.add_argument("--role", required=True, choices=units.ROLES)
    i.add_argument("--robot", required=True, help="this host's identity (robot name, or 'base')")
    i.add_argument("--root", type=Path, default=Path("/"), help="install under this directory (default /)")
    i.add_argument("--no-enable", action="store_true", help="write the files but do not enable the target")
    i.add_argument("--services", help="comma-separated services (default: the role's usual set)")
    i.add_argument(
        "--base",
        default="tls/base:7447",
        help="the base's endpoints robots reach, comma-separated, primary first",
    )
    i.add_argument("--fleet", default="", help="base: the robots allowed in, comma-separated")
    i.add_argument(
        "--fallback",
        default="",
        help="robot: the base over the fallback radio (tls/HOST:PORT); adds the bridge's unit",
    )
    i.add_argument(
        "--fallback-interface",
        default="",
        help="the fallback radio's interface (robot: with --fallback; base: adds its fallback router)",
    )
    i.add_argument("--pki", type=Path, help="copy ca.pem and this host's pair from this directory")
    i.add_argument("--python", type=Path, default=Path(sys.executable), help="interpreter the units run")
    i.add_argument("--force", action="store_true", help="overwrite an existing sextant.toml")
    i.set_defaults(func=cmd_install)
    r = deploy.add_parser("router", help="run this host's Zenoh router ([router] of the config)")
    r.add_argument("--config", required=True, type=Path)
    r.add_argument("--table", default="router", help="the table to run (the base's fallback_router)")
    r.set_defaults(func=lambda args: router.main(args.config, args.table))
    m = deploy.add_parser("mote", help="run a robot's fallback-radio bridge ([mote] of the config)")
    m.add_argument("--config", required=True, type=Path)
    m.add_argument("--robot", required=True, help="this robot's name")
    m.set_defaults(func=lambda args: mote.main(args.config, args.robot))


def _register_certs(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("certs", help="make the fleet CA and host certificates (openssl)")
    p.add_argument("--dir", type=Path, default=DEFAULT_PKI, help=f"key directory (default {DEFAULT_PKI})")
    p.add_argument("--allow-in-repository", action="store_true", help=argparse.SUPPRESS)
    c = p.add_subparsers(dest="certs_command", required=True, metavar="ACTION")
    c.add_parser("init", help="make the fleet CA").set_defaults(func=cmd_certs_init)
    r = c.add_parser("robot", help="make a robot's certificate (common name = robot name)")
    r.add_argument("name")
    r.set_defaults(func=cmd_certs_robot)
    b = c.add_parser("base", help="make the base's certificate")
    b.add_argument("--host", action="append", default=[],
                   help="a DNS name or IP robots use to reach the base (repeatable)")  # fmt: skip
    b.set_defaults(func=cmd_certs_issue, name=fleet.BASE_CN)


def cmd_certs_init(args: argparse.Namespace) -> int:
    cert = certs.init(args.dir, allow_in_repository=args.allow_in_repository)
    print(f"fleet CA written: {cert} (its key beside it: keep that directory on the operator's machine)")
    return 0


def cmd_certs_robot(args: argparse.Namespace) -> int:
    """A robot's certificate: its common name must be usable as the robot's ``--robot`` name."""
    if args.name == fleet.BASE_CN:
        raise CommandError(f"{args.name!r} is the base's identity: use `sextant certs base`")
    if problem := st.robot_name_problem(args.name):
        raise CommandError(f"robot name {args.name!r}: {problem}")
    return cmd_certs_issue(args)


def cmd_certs_issue(args: argparse.Namespace) -> int:
    hosts = [*getattr(args, "host", []), *(["localhost", "127.0.0.1"] if args.name == fleet.BASE_CN else [])]
    plan = certs.CertPlan(args.name, hosts)
    cert, key = certs.issue(args.dir, plan, allow_in_repository=args.allow_in_repository)
    print(f"certificate for {args.name!r} ({plan.subject_alt_names()}): {cert}, key {key}")
    return 0


def _under(root: Path, path: Path) -> Path:
    return root / path.relative_to("/")


def _split(text: str) -> list[str]:
    return [part.strip() for part in text.split(",") if part.strip()]


def _mote_table(args: argparse.Namespace) -> dict[str, list[str]] | None:
    """The robot's ``[mote]`` table of ``--fallback`` and ``--fallback-interface`` (None without one)."""
    if args.role == "base" and args.fallback:
        raise CommandError("--fallback: only a robot runs the bridge (a base takes --fallback-interface)")
    if args.role == "base" or (not args.fallback and not args.fallback_interface):
        return None
    table = {"connect": _split(args.fallback), "interfaces": _split(args.fallback_interface)}
    try:
        from_table(mote.MoteConfig, table, "--fallback/--fallback-interface")
    except ConfigError as exc:
        raise CommandError(str(exc)) from None
    if not all(endpoint.startswith("tls/") for endpoint in table["connect"]):
        raise CommandError(f"--fallback: {args.fallback!r} is not a tls/ endpoint")
    return table


def _check_host(args: argparse.Namespace, services: list[str]) -> None:
    """What can be wrong with the command line, found before anything is written."""
    if args.role == "base" and args.robot != fleet.BASE_CN:
        raise CommandError(f"--robot {args.robot!r}: the base's identity is {fleet.BASE_CN!r}")
    if args.role == "robot" and args.robot == fleet.BASE_CN:
        raise CommandError(f"--robot {args.robot!r} is the base's identity: name the robot (or --role base)")
    unknown = [s for s in services if s not in SERVICES] if services else ["(none given)"]
    if unknown:
        raise CommandError(f"--services: unknown {', '.join(unknown)}; known: {', '.join(sorted(SERVICES))}")
    if args.pki is not None:
        certs.check_host_pki(args.pki.expanduser(), args.robot)


HIDDEN_FROM_UNITS = (Path("/home"), Path("/root"), Path("/run/user"))
"""What the units' ``ProtectHome=yes`` hides from the services."""


def _hidden_part(python: Path) -> str | None:
    """Why the units could not run ``python`` (it or the Sextant it imports is under a home), or None."""
    parts = [python.resolve()]
    if python.absolute() == Path(sys.executable).absolute():  # this environment: its Sextant too
        parts.append(Path(__file__).resolve().parent)
    for part in parts:
        hidden = next((h for h in HIDDEN_FROM_UNITS if part.is_relative_to(h)), None)
        if hidden is not None:
            return f"{part} is under {hidden}, which the units' ProtectHome=yes hides from the services"
    return None


def _check_python(args: argparse.Namespace, root: Path) -> None:
    """A live install whose units could not start is refused; one under --root (an image) is warned of."""
    problem = _hidden_part(args.python)
    if problem is None:
        return
    text = (f"--python {args.python}: {problem}; install Sextant outside home directories "
            "(deploy/README.md: /opt/sextant) and pass its interpreter")  # fmt: skip
    if root.resolve() == Path("/"):
        raise CommandError(text)
    print(f"warning: {text}", file=sys.stderr)


def cmd_install(args: argparse.Namespace) -> int:
    services = _split(args.services) if args.services else units.ROLE_SERVICES[args.role]
    _check_host(args, services)
    _check_python(args, args.root)
    mote_table = _mote_table(args)
    radio = _split(args.fallback_interface) if args.role == "base" else []
    plan = units.UnitPlan(args.role, services, python=args.python.absolute(), mote=mote_table is not None,
                          fallback_router=bool(radio))  # fmt: skip
    try:
        fleet_plan = fleet.FleetPlan(
            base_endpoints=_split(args.base), robots=_split(args.fleet), fallback_interfaces=radio
        )
        fleet_plan.validate()
        unit_files = units.units(plan)
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    root: Path = args.root.absolute()  # systemd-sysusers and systemctl --root take it from another cwd
    unit_dir = root / units.UNIT_DIR
    unit_dir.mkdir(parents=True, exist_ok=True)
    for name, text in unit_files.items():
        (unit_dir / name).write_text(text)
    _write_config(root, args, plan, fleet_plan, mote_table)
    owner = _make_user(root, plan) if plan.user else None
    if args.pki is not None:
        target = _under(root, units.CONFIG_DIR / "pki")
        certs.copy_host_pki(args.pki.expanduser(), args.robot, target, owner)
    print(f"wrote {', '.join(unit_files)} to {unit_dir}")
    if not args.no_enable:
        _enable(root, f"sextant-{args.role}.target")
    return 0


def _write_config(
    root: Path,
    args: argparse.Namespace,
    plan: units.UnitPlan,
    fleet_plan: fleet.FleetPlan,
    mote_table: dict[str, list[str]] | None,
) -> None:
    pki = fleet.Pki(units.CONFIG_DIR / "pki", args.robot)
    make = fleet.base_config if args.role == "base" else fleet.robot_config
    document = make(fleet_plan, pki, units.STATE_DIR)
    if mote_table is not None:
        document["mote"] = mote_table
    config = _under(root, plan.config)
    config.parent.mkdir(parents=True, exist_ok=True)
    _under(root, plan.environment).write_text(f"SEXTANT_ROBOT={args.robot}\n")
    if config.exists() and not args.force:
        print(f"kept the existing {config} (--force replaces it)")
        if mote_table is not None and "[mote]" not in config.read_text():
            print(f"note: {config} has no [mote] table; sextant-mote.service needs one (or --force)")
        return
    config.write_text(
        toml.dumps(document, f"Sextant {args.role} {args.robot!r}: written by `sextant deploy install`.")
    )


def _make_user(root: Path, plan: units.UnitPlan) -> tuple[int, int] | None:
    """Write the sysusers.d entry and let systemd-sysusers make the user; its (uid, gid) under ``root``."""
    entry = root / units.SYSUSERS
    entry.parent.mkdir(parents=True, exist_ok=True)
    entry.write_text(units.sysusers(plan))
    tool = shutil.which("systemd-sysusers")
    if tool is None:
        log.warning("systemd-sysusers is not installed: user %r is made at boot", plan.user)
        return None
    argv = [tool, str(entry)] if root.resolve() == Path("/") else [tool, f"--root={root}", str(entry)]
    done = subprocess.run(argv, capture_output=True, text=True)
    if done.returncode != 0:
        raise CommandError(f"systemd-sysusers failed: {done.stderr.strip()}")
    passwd = root / "etc" / "passwd"
    for line in passwd.read_text().splitlines() if passwd.exists() else []:
        fields = line.split(":")
        if fields[0] == plan.user:
            return int(fields[2]), int(fields[3])
    raise CommandError(f"{passwd}: systemd-sysusers did not make user {plan.user!r}")


def _enable(root: Path, target: str) -> None:
    systemctl = shutil.which("systemctl")
    if systemctl is None:
        raise CommandError("systemctl is not installed: install systemd, or pass --no-enable")
    live = root.resolve() == Path("/")
    commands = [[systemctl, "daemon-reload"], [systemctl, "enable", target]] if live else [
        [systemctl, f"--root={root}", "enable", target]
    ]  # fmt: skip
    for argv in commands:
        done = subprocess.run(argv, capture_output=True, text=True)
        if done.returncode != 0:
            raise CommandError(f"{' '.join(argv[1:])} failed: {done.stderr.strip()}")
    print(f"enabled {target}" + ("" if live else f" under {root}"))
