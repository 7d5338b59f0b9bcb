"""``sextant operators add|remove|list``: the accounts file of the operator's page.

The file holds salted scrypt hashes (never a password) and is kept out of any repository, like the
fleet's keys: a file inside a Git work tree is refused. The password is asked for twice on a terminal,
or read from the first line of standard input with ``--password-stdin`` (for provisioning scripts).
"""

from __future__ import annotations

import argparse
import getpass
import sys
from pathlib import Path

from sextant.errors import CommandError
from sextant.paths import inside_git_tree
from sextant.services.ui import accounts as acc


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("operators", help="accounts of the operator's page (salted password hashes)")
    where = f"accounts file (default {acc.DEFAULT_ACCOUNTS}); set it as [ui] accounts"
    p.add_argument("--file", type=Path, default=acc.DEFAULT_ACCOUNTS, help=where)
    c = p.add_subparsers(dest="operators_command", required=True, metavar="ACTION")
    a = c.add_parser("add", help="add an account or change its password and role")
    a.add_argument("name")
    a.add_argument("--role", choices=acc.ROLES, default="viewer", help="viewer sees; operator also commands")
    a.add_argument("--password-stdin", action="store_true", help="read the password from standard input")
    a.set_defaults(func=cmd_add)
    r = c.add_parser("remove", help="remove an account (its sessions end at once)")
    r.add_argument("name")
    r.set_defaults(func=cmd_remove)
    c.add_parser("list", help="list the accounts and their roles").set_defaults(func=cmd_list)


def _path(args: argparse.Namespace) -> Path:
    path = args.file.expanduser().absolute()
    repo = inside_git_tree(path.parent)
    if repo is not None:
        raise CommandError(
            f"{path} is inside the Git work tree {repo}: accounts must not go into a repository"
        )
    return path


def _load(path: Path) -> dict[str, acc.Account]:
    try:
        return acc.read_accounts(path) if path.exists() else {}
    except acc.AccountError as exc:
        raise CommandError(str(exc)) from None


def _password(from_stdin: bool) -> str:
    if from_stdin:
        password = sys.stdin.readline().rstrip("\r\n")
    else:
        password = getpass.getpass("password: ")
        if getpass.getpass("again: ") != password:
            raise CommandError("the two passwords differ")
    try:
        acc.check_password_strength(password)
    except acc.AccountError as exc:
        raise CommandError(str(exc)) from None
    return password


def cmd_add(args: argparse.Namespace) -> int:
    path = _path(args)
    if not acc.NAME.match(args.name):
        raise CommandError(f"name {args.name!r}: letters, digits, '_', '.', '@' or '-', at most 63")
    accounts = _load(path)
    hashed = acc.hash_password(_password(args.password_stdin))
    existed = args.name in accounts
    accounts[args.name] = acc.Account(args.name, args.role, hashed)
    acc.write_accounts(path, accounts)
    print(f"{'updated' if existed else 'added'} {args.name} ({args.role}) in {path}")
    return 0


def cmd_remove(args: argparse.Namespace) -> int:
    path = _path(args)
    accounts = _load(path)
    if accounts.pop(args.name, None) is None:
        raise CommandError(f"{path}: no account {args.name!r}")
    acc.write_accounts(path, accounts)
    print(f"removed {args.name} from {path}")
    return 0


def cmd_list(args: argparse.Namespace) -> int:
    path = _path(args)
    if not path.exists():
        raise CommandError(f"{path}: no accounts file (`sextant operators --file {path} add NAME` makes one)")
    for account in sorted(_load(path).values(), key=lambda a: a.name):
        print(f"{account.name}\t{account.role}")
    return 0
