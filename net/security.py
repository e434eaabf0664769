"""Keys and who may talk to whom: CURVE certificates, an allow-list, loopback rules.

``swarmcap keys DIR --name NAME`` writes ``DIR/NAME.key`` (public) and
``DIR/NAME.key_secret`` (public and secret), in ``zmq.auth``'s certificate format. The
secret file is created with mode 0600 (never readable by others, not even for an
instant), and a secret file that others may read or change is refused.

- A worker serves with its secret certificate (``--key worker.key_secret``) and admits
  only clients whose public certificates lie in its allow-list folder (``--allow DIR``),
  checked by ``zmq.auth``'s ZAP handler: an unknown client never completes the
  handshake, so not one of its messages reaches the worker.
- Workers of a cluster may share one certificate or have one each; each worker's
  public key travels to its peers in the session (over the authenticated channel), and
  every worker's public key must be in every other worker's allow-list (they subscribe
  to each other's bests).
- A coordinator connects with its own certificate (``--key coordinator.key_secret``) and
  the workers' public key (``--server-key worker.key``).
- Without keys, traffic is plain TCP: allowed on loopback, anywhere else only with
  ``--insecure``.
"""
from __future__ import annotations

import datetime
import ipaddress
import os
import re
import stat
from dataclasses import dataclass
from pathlib import Path

import zmq
import zmq.auth


class KeyFileError(ValueError):
    """A key file or allow-list that cannot be used (the message names the file)."""


def make_keys(directory: str | os.PathLike, name: str, force: bool = False) -> tuple[Path, Path]:
    """Create ``directory/name.key`` and ``name.key_secret``; refuses to overwrite unless ``force``."""
    if not re.fullmatch(r"[A-Za-z0-9_.-]{1,64}", name):
        raise KeyFileError(f"key name {name!r}: use 1-64 letters, digits, '_', '.' or '-'")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    public, secret = directory / f"{name}.key", directory / f"{name}.key_secret"
    if not force and (public.exists() or secret.exists()):
        raise KeyFileError(f"{public} or {secret} exists; pass --force to replace them")
    public_key, secret_key = zmq.curve_keypair()
    stamp = datetime.datetime.now().isoformat(timespec="seconds")
    body = f'metadata\ncurve\n    public-key = "{public_key.decode()}"\n'
    _write_private(public, f"#   ZeroMQ CURVE Public Certificate (swarmcap keys, {stamp})\n\n{body}", 0o644)
    _write_private(secret, f"#   ZeroMQ CURVE **Secret** Certificate (swarmcap keys, {stamp})\n"
                           f"#   DO NOT PROVIDE THIS FILE TO OTHER USERS nor change its permissions.\n\n"
                           f'{body}    secret-key = "{secret_key.decode()}"\n', 0o600)
    return public, secret


def _write_private(path: Path, text: str, mode: int) -> None:
    """Write ``text`` to ``path`` through a temporary file created with ``mode`` (os.open), then
    renamed over it: the secret is never in a file with wider permissions."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
    try:
        os.fchmod(fd, mode)             # the umask may have narrowed it; never widened
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def check_private(path: str | os.PathLike) -> None:
    """Refuse a secret-key file that users other than its owner may read or change."""
    try:
        mode = os.stat(path).st_mode
    except OSError as exc:
        raise KeyFileError(f"{path}: cannot read the secret key ({exc.strerror})") from None
    if mode & 0o077:
        raise KeyFileError(f"{path}: the secret key is open to other users (mode {stat.S_IMODE(mode):04o}); "
                           f"make it private with `chmod 600 {path}`")


def _certificate(path: str | os.PathLike) -> tuple[bytes | None, bytes | None]:
    """(public, secret) Z85 keys of a certificate file; secret is None in a public one."""
    try:
        return zmq.auth.load_certificate(str(path))
    except (OSError, ValueError) as exc:
        raise KeyFileError(f"{path}: not a ZeroMQ certificate ({exc})") from None


def load_public_key(path: str | os.PathLike) -> bytes:
    """The Z85 public key of a certificate file (public or secret)."""
    public, _ = _certificate(path)
    if not public:
        raise KeyFileError(f"{path}: no public-key line")
    return public


@dataclass(frozen=True)
class NodeKeys:
    """A node's own CURVE key pair (Z85 bytes), loaded from a ``.key_secret`` file."""

    public: bytes
    secret: bytes
    source: str = ""

    @classmethod
    def load(cls, path: str | os.PathLike) -> "NodeKeys":
        public, secret = _certificate(path)
        if not secret:
            raise KeyFileError(f"{path}: has no secret key; give the .key_secret file made by `swarmcap keys`")
        check_private(path)
        return cls(public=public, secret=secret, source=str(path))

    @property
    def public_text(self) -> str:
        return self.public.decode("ascii")

    def make_server(self, sock: zmq.Socket) -> None:
        """Make ``sock`` a CURVE server with this key pair (before bind)."""
        sock.curve_secretkey = self.secret
        sock.curve_publickey = self.public
        sock.curve_server = True

    def make_client(self, sock: zmq.Socket, server_public: str | bytes) -> None:
        """Make ``sock`` a CURVE client of the server with ``server_public`` (before connect)."""
        key = server_public.encode("ascii") if isinstance(server_public, str) else server_public
        if len(key) != 40:
            raise KeyFileError(f"a CURVE public key has 40 Z85 characters, got {len(key)}")
        sock.curve_secretkey = self.secret
        sock.curve_publickey = self.public
        sock.curve_serverkey = key


@dataclass(frozen=True)
class ClientKeys:
    """What a coordinator needs: its own key pair and the workers' public key."""

    own: NodeKeys
    server_public: bytes

    @classmethod
    def load(cls, key: str | os.PathLike, server_key: str | os.PathLike) -> "ClientKeys":
        return cls(own=NodeKeys.load(key), server_public=load_public_key(server_key))

    def make_client(self, sock: zmq.Socket) -> None:
        self.own.make_client(sock, self.server_public)


def allowed_keys(folder: str | os.PathLike) -> list[Path]:
    """The public certificates (``*.key``) of an allow-list folder; at least one."""
    folder = Path(folder)
    if not folder.is_dir():
        raise KeyFileError(f"{folder}: the allow-list must be a folder of public .key files")
    keys = sorted(folder.glob("*.key"))
    if not keys:
        raise KeyFileError(f"{folder}: no public .key files; copy there the .key file of every client to admit")
    for k in keys:
        load_public_key(k)
    return keys


def start_authenticator(context: zmq.Context, allow: str | os.PathLike):
    """A running ``ThreadAuthenticator`` admitting the CURVE clients of the allow-list folder."""
    from zmq.auth.thread import ThreadAuthenticator

    allowed_keys(allow)
    auth = ThreadAuthenticator(context)
    auth.start()
    auth.configure_curve(domain="*", location=str(allow))
    return auth


_LOCAL_HOSTS = {"localhost", "127.0.0.1", "::1", "[::1]"}


def endpoint_host(endpoint: str) -> tuple[str, str]:
    """``(transport, host)`` of a ZeroMQ endpoint such as ``tcp://10.0.0.2:5601``."""
    m = re.fullmatch(r"(tcp|ipc|inproc)://(.+)", endpoint)
    if not m:
        raise ValueError(f"endpoint {endpoint!r}: expected tcp://HOST:PORT (or ipc://PATH)")
    transport, rest = m.groups()
    if transport != "tcp":
        return transport, rest
    host = rest.rsplit(":", 1)[0] if ":" in rest else rest
    return transport, host.split(";")[-1]


def is_loopback(endpoint: str) -> bool:
    transport, host = endpoint_host(endpoint)
    if transport in ("ipc", "inproc"):
        return True
    if host in _LOCAL_HOSTS:
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def check_bind(endpoint: str, keys: NodeKeys | None, allow, insecure: bool) -> None:
    """Refuse a plain-TCP bind beyond loopback unless ``insecure``; keys need an allow-list."""
    if keys is not None and allow is None:
        raise KeyFileError("--key needs --allow: a folder of the public .key files of the clients to admit")
    if allow is not None and keys is None:
        raise KeyFileError("--allow needs --key: this node's .key_secret file")
    if keys is None and not insecure and not is_loopback(endpoint):
        raise KeyFileError(f"{endpoint} is not a loopback address: give --key and --allow (see `swarmcap keys`), "
                        "or --insecure to accept unauthenticated, unencrypted connections")
