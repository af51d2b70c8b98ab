"""Credentials per part of a robot (issue: only the robot's own parts may drive it, item 1).

    omnirt-deploy keys ROBOT.toml [--dir DIR] [--rotate] [--for PART --export FILE]

Each part (the master, every board, the simulator, drive, teleop, the monitor, calibrate,
wheel-test, the serial router) gets its own user name and a long random password, in a folder
outside the repository: ``$OMNIRT_KEYS`` or ``~/.config/omnirt/keys/<robot>/`` (mode 0700), one
``<part>.pw`` file each (mode 0600, the password on its first line) and ``users.txt``, the usrpwd
dictionary a router reads (``user:password`` a line, mode 0600). Existing credentials are kept
unless ``--rotate``; passwords are never printed in full. ``--for PART --export FILE`` writes one
part's user and password for another machine (a laptop's teleop); for a robot with a TLS
listener, the robot's CA and a client certificate for the part too (omnirt.deploy._tls).
"""

from __future__ import annotations

import os
import secrets
from dataclasses import dataclass
from pathlib import Path

from ..config import RobotConfig
from ..hints import deploy_command
from ..keystore import KeyError_, check_private, keys_dir, read_password, write_private
from ..security import Credentials, TlsIdentity, parts_of, user_of

__all__ = ["KeyError_", "keys_dir", "parts_of", "make_keys", "read_password", "export_part",
           "has_tls"]

PASSWORD_BYTES = 24  # 32 URL-safe characters: no offline guessing from a sniffed nonce and HMAC


@dataclass(frozen=True)
class KeysReport:
    folder: Path
    created: list[str]
    kept: list[str]


def make_keys(cfg: RobotConfig, folder: Path | str | None = None, rotate: bool = False) -> KeysReport:
    """Create the missing credentials (all of them with ``rotate``) and rewrite users.txt."""
    d = keys_dir(cfg, folder)
    repo = Path(__file__).resolve().parents[3]
    if d.resolve().is_relative_to(repo):
        raise KeyError_(f"{d}: inside the repository; credentials must live outside it (--dir or $OMNIRT_KEYS)")
    d.mkdir(parents=True, exist_ok=True, mode=0o700)
    os.chmod(d, 0o700)
    created, kept = [], []
    for part in parts_of(cfg):
        f = d / f"{part}.pw"
        if f.exists() and not rotate:
            read_password(f)
            kept.append(part)
        else:
            write_private(f, secrets.token_urlsafe(PASSWORD_BYTES) + "\n")
            created.append(part)
    # The dictionary holds every part in the folder, not only this file's: two files of one
    # robot (the same name, other boards) share the folder, and the router of either must not
    # lock the other's boards out. (The access control gives a part no rights unless the robot
    # file it runs from has it.) Written whole and then renamed: a router starting meanwhile
    # never reads half a file.
    users = [f"{user_of(cfg, f.stem)}:{read_password(f)}" for f in sorted(d.glob("*.pw"))]
    tmp = d / "users.txt.new"
    write_private(tmp, "\n".join(users) + "\n")
    os.replace(tmp, d / "users.txt")
    if has_tls(cfg):  # the robot's CA and its router's certificate, for its TLS listener
        from ._tls import make_tls
        created += make_tls(cfg, d, rotate)
    return KeysReport(d, created, kept)


def has_tls(cfg: RobotConfig) -> bool:
    """Whether the robot's router listens on (or its parts join) a TLS link."""
    return any(ep.startswith("tls/") for ep in (*cfg.zenoh.listen, *cfg.zenoh.connect))


def export_part(cfg: RobotConfig, part: str, out: Path | str, folder: Path | str | None = None,
                host: str | None = None) -> list[Path]:
    """Write ``part``'s user and password (``user = ...``, ``password = ...``) to ``out`` (0600),
    with its TLS client identity when the robot has a TLS link. For ``ros2`` also the session
    config rmw_zenoh reads (``out`` with the suffix .json5, the TLS identity inline). Returns the
    files written, ``out`` first."""
    if part not in parts_of(cfg):
        raise KeyError_(f"--for {part}: not a part of {cfg.name} ({', '.join(parts_of(cfg))})")
    d = keys_dir(cfg, folder)
    f = d / f"{part}.pw"
    if not f.exists():
        raise KeyError_(f"{f}: no credentials yet: run {deploy_command()} keys {cfg.path} first")
    pw = read_password(f)
    path = Path(out)
    written = [path]
    text = f'user = "{user_of(cfg, part)}"\npassword = "{pw}"\nrobot = "{cfg.name}"\n'
    ident: tuple[str, str, str] | None = None
    if has_tls(cfg):
        from ._tls import client_identity, make_tls
        make_tls(cfg, d)
        ident = client_identity(cfg, d, part)
        ca, cert, key = ident
        text += ("\n# Mutual TLS with the robot's router: its CA, and this part's certificate and key.\n"
                 f'[tls]\nca = """\n{ca}"""\ncert = """\n{cert}"""\nkey = """\n{key}"""\n')
    write_private(path, text)
    if part == "ros2":
        from ._ros2 import session_config, session_endpoint
        try:
            ep = session_endpoint(cfg, host)
        except ValueError as e:
            raise KeyError_(str(e)) from None
        conf = path.with_suffix(".json5")
        tls = TlsIdentity(*ident) if ident is not None else None
        write_private(conf, session_config(cfg, Credentials(user_of(cfg, part), pw, tls), ep))
        written.append(conf)
    return written


def masked(pw: str) -> str:
    """What may be shown of a password: its first four characters."""
    return pw[:4] + "…"
