"""ZeroMQ CURVE keys for the capture network: the data are patients', so the server and every
client authenticate each other and the traffic is encrypted.

A keys folder (made by `kviz keys`) holds

    server.key_secret, server.key          the server's pair (the secret stays on the server)
    clients/<name>.key                     the public key of every client allowed in
    clients-secret/<name>.key_secret       each client's pair, to copy to that computer

A client needs its own pair and the server's public key; the server needs its pair and the
clients/ folder. A client whose public key is not in clients/ is refused by the server's
authenticator before any message is read (zmq.auth, ZAP).
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import zmq
import zmq.auth
from zmq.auth.thread import ThreadAuthenticator

from kviz.errors import KvizError, file_error

SERVER = "server"
CLIENTS_PUBLIC = "clients"
CLIENTS_SECRET = "clients-secret"


@dataclass(frozen=True)
class KeyPair:
    public: bytes
    secret: bytes


def make_keys(folder: Path, client_names: list[str]) -> list[Path]:
    """The server's pair and one pair per client; existing keys are kept, never replaced."""
    folder = Path(folder)
    written = []
    written += _make_pair(folder, SERVER)
    for name in client_names:
        made = _make_pair(folder / CLIENTS_SECRET, name)
        if made:
            public = folder / CLIENTS_PUBLIC / f"{name}.key"
            public.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(folder / CLIENTS_SECRET / f"{name}.key", public)
            written += [*made, public]
    return written


def _make_pair(folder: Path, name: str) -> list[Path]:
    if (folder / f"{name}.key_secret").exists():
        return []
    folder.mkdir(parents=True, exist_ok=True)
    public, secret = zmq.auth.create_certificates(folder, name)
    Path(secret).chmod(0o600)
    return [Path(public), Path(secret)]


def load_pair(path: Path) -> KeyPair:
    """A `.key_secret` file (it holds both halves)."""
    try:
        public, secret = zmq.auth.load_certificate(path)
    except (OSError, ValueError) as error:
        raise file_error(path, f"not a readable CURVE key pair ({error})") from None
    if secret is None:
        raise file_error(path, "holds no secret key (use the .key_secret file)")
    return KeyPair(public, secret)


def load_public(path: Path) -> bytes:
    try:
        public, _ = zmq.auth.load_certificate(path)
    except (OSError, ValueError) as error:
        raise file_error(path, f"not a readable CURVE public key ({error})") from None
    return public


def secure_server_socket(socket: zmq.Socket, keys_dir: Path) -> None:
    pair = load_pair(Path(keys_dir) / f"{SERVER}.key_secret")
    socket.curve_secretkey = pair.secret
    socket.curve_publickey = pair.public
    socket.curve_server = True


def secure_client_socket(socket: zmq.Socket, client_secret: Path, server_public: Path) -> None:
    pair = load_pair(client_secret)
    socket.curve_secretkey = pair.secret
    socket.curve_publickey = pair.public
    socket.curve_serverkey = load_public(server_public)


def start_authenticator(context: zmq.Context, keys_dir: Path) -> ThreadAuthenticator:
    """Lets in only the clients whose public keys are in keys_dir/clients/."""
    allowed = Path(keys_dir) / CLIENTS_PUBLIC
    if not allowed.is_dir():
        raise KvizError(f"{allowed}: no client keys folder (make keys with `kviz keys`)")
    authenticator = ThreadAuthenticator(context)
    authenticator.start()
    authenticator.configure_curve(domain="*", location=str(allowed))
    return authenticator
