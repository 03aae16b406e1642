"""capture.transfer: chunked, resumable, sha256-verified moves from a client's store to the server,
driven through a fake transport (request_chunk calling read_chunk directly)."""

from __future__ import annotations

import hashlib
import json
import os
import re

import pytest

from capture.transfer import (
    IncomingFile,
    TransferFailed,
    TransferRefused,
    delete_after_server_verified,
    describe_files,
    fetch_file,
    path_in_store,
    read_chunk,
    resolve_in_store,
)

CHUNK = 64  # small chunks: many of them in a few hundred bytes
RECORDING = "proj/S01/avenue/walk1"


class ConnectionDropped(Exception):
    """What a transport raises when the client goes away mid-transfer."""


@pytest.fixture
def store(tmp_path):
    root = tmp_path / "client-store"
    (root / RECORDING).mkdir(parents=True)
    return root


def put(store, name, data: bytes) -> str:
    (store / name).parent.mkdir(parents=True, exist_ok=True)
    (store / name).write_bytes(data)
    return name


def payload(size_bytes: int) -> bytes:
    return bytes((index * 7 + 3) % 251 for index in range(size_bytes))


class Client:
    """The client's side of the wire: serves read_chunk, records what was asked, and can drop
    the connection or damage one answer in transit."""

    def __init__(self, store, name, *, drop_after_calls=None, flip_byte_in_calls=()):
        self.store, self.name = store, name
        self.drop_after_calls = drop_after_calls
        self.flip_byte_in_calls = set(flip_byte_in_calls)
        self.offsets_requested = []

    def __call__(self, offset, size):
        calls_so_far = len(self.offsets_requested)
        if self.drop_after_calls is not None and calls_so_far >= self.drop_after_calls:
            raise ConnectionDropped("client went away")
        self.offsets_requested.append(offset)
        data, digest = read_chunk(self.store, self.name, offset, size)
        if len(self.offsets_requested) in self.flip_byte_in_calls:
            data = bytes([data[0] ^ 0x01]) + data[1:]  # damaged after the sender hashed it
        return data, digest


def fetch(store, name, destination, **options):
    """The server's fetch of one described file, through a Client."""
    [description] = [d for d in describe_files(store, RECORDING) if d["name"] == name]
    client = options.pop("client", None) or Client(store, name)
    result = fetch_file(client, destination, description["size_bytes"], description["sha256"],
                        chunk_bytes=CHUNK, **options)
    return result, client


# --- whole transfers ---------------------------------------------------------------------------


def test_multi_chunk_file_transfers_and_verifies(store, tmp_path):
    data = payload(10 * CHUNK + 17)
    name = put(store, f"{RECORDING}/K1.rrd", data)
    destination = tmp_path / "server" / "K1.rrd"
    progress = []
    result, client = fetch(store, name, destination, on_progress=lambda *p: progress.append(p))
    assert result == destination and destination.read_bytes() == data
    assert client.offsets_requested == [index * CHUNK for index in range(11)]
    assert progress[-1] == (len(data), len(data)) and len(progress) == 11
    assert not (tmp_path / "server" / "K1.rrd.part").exists()
    assert not (tmp_path / "server" / "K1.rrd.part.json").exists()


def test_interrupted_transfer_resumes_with_only_the_remaining_chunks(store, tmp_path):
    data = payload(8 * CHUNK)
    name = put(store, f"{RECORDING}/K2.rrd", data)
    destination = tmp_path / "server" / "K2.rrd"
    with pytest.raises(ConnectionDropped):
        fetch(store, name, destination, client=Client(store, name, drop_after_calls=3))
    progress = json.loads((tmp_path / "server" / "K2.rrd.part.json").read_text())
    assert progress["verified_bytes"] == 3 * CHUNK and not destination.exists()
    _, client = fetch(store, name, destination)
    assert client.offsets_requested == [index * CHUNK for index in range(3, 8)]
    assert destination.read_bytes() == data


def test_a_byte_flipped_in_transit_is_detected_and_fetched_again(store, tmp_path):
    data = payload(5 * CHUNK)
    name = put(store, f"{RECORDING}/K3.rrd", data)
    destination = tmp_path / "server" / "K3.rrd"
    client = Client(store, name, flip_byte_in_calls={2})
    fetch(store, name, destination, client=client)
    assert client.offsets_requested == [0, CHUNK, CHUNK, 2 * CHUNK, 3 * CHUNK, 4 * CHUNK]
    assert destination.read_bytes() == data


def test_a_chunk_failing_every_retry_fails_and_keeps_what_was_verified(store, tmp_path):
    name = put(store, f"{RECORDING}/K4.rrd", payload(4 * CHUNK))
    destination = tmp_path / "server" / "K4.rrd"
    client = Client(store, name, flip_byte_in_calls={2, 3, 4})
    with pytest.raises(TransferFailed, match="chunk at byte 64 failed its check 3 times"):
        fetch(store, name, destination, client=client, retries_per_chunk=2)
    assert not destination.exists()
    _, resumed = fetch(store, name, destination)
    assert resumed.offsets_requested == [CHUNK, 2 * CHUNK, 3 * CHUNK]


def test_a_file_changed_after_it_was_described_fails_and_is_not_renamed(store, tmp_path):
    data = payload(3 * CHUNK)
    name = put(store, f"{RECORDING}/K5.rrd", data)
    [description] = describe_files(store, RECORDING)
    put(store, name, data[:100] + b"X" + data[101:])  # same size: every chunk hashes fine
    destination = tmp_path / "server" / "K5.rrd"
    client = Client(store, name)
    with pytest.raises(TransferFailed, match=r"sha256 mismatch.*not renamed into place"):
        fetch_file(client, destination, description["size_bytes"], description["sha256"],
                   chunk_bytes=CHUNK)
    assert not destination.exists()
    assert not (tmp_path / "server" / "K5.rrd.part").exists()
    [kept] = (tmp_path / "server").glob("K5.rrd.corrupt-*")
    assert kept.read_bytes() == (store / name).read_bytes()
    # The next attempt starts again from byte 0 rather than trusting the bad bytes.
    retry = IncomingFile(destination, description["size_bytes"], description["sha256"])
    assert retry.next_offset == 0


def test_zero_byte_file(store, tmp_path):
    name = put(store, f"{RECORDING}/empty.csv", b"")
    destination = tmp_path / "server" / "empty.csv"
    result, client = fetch(store, name, destination)
    assert result.read_bytes() == b"" and client.offsets_requested == []
    assert not (tmp_path / "server" / "empty.csv.part").exists()


# --- never overwrite ---------------------------------------------------------------------------


def test_an_existing_destination_with_other_content_is_never_overwritten(store, tmp_path):
    name = put(store, f"{RECORDING}/K1.rrd", payload(2 * CHUNK))
    destination = tmp_path / "server" / "K1.rrd"
    destination.parent.mkdir()
    destination.write_bytes(b"the server's own bytes")
    with pytest.raises(TransferRefused, match="exists already with other content"):
        fetch(store, name, destination)
    assert destination.read_bytes() == b"the server's own bytes"


def test_an_existing_verified_destination_is_complete_without_requests(store, tmp_path):
    data = payload(2 * CHUNK)
    name = put(store, f"{RECORDING}/K1.rrd", data)
    destination = tmp_path / "server" / "K1.rrd"
    fetch(store, name, destination)
    modified_ns = destination.stat().st_mtime_ns
    result, client = fetch(store, name, destination)
    assert result == destination and client.offsets_requested == []
    assert destination.stat().st_mtime_ns == modified_ns


def test_a_destination_appearing_before_the_rename_is_not_replaced(store, tmp_path):
    data = payload(CHUNK)
    destination = tmp_path / "server" / "K1.rrd"
    incoming = IncomingFile(destination, len(data), hashlib.sha256(data).hexdigest())
    assert incoming.accept(0, data, hashlib.sha256(data).hexdigest())
    destination.write_bytes(b"written meanwhile")
    with pytest.raises(TransferRefused, match="nothing was overwritten"):
        incoming.complete()
    assert destination.read_bytes() == b"written meanwhile"


# --- IncomingFile: what it accepts and how it resumes -----------------------------------------


def sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def test_accept_refuses_bad_hashes_wrong_offsets_and_overlong_chunks(tmp_path):
    data = payload(2 * CHUNK)
    incoming = IncomingFile(tmp_path / "f", len(data), sha(data))
    first, second = data[:CHUNK], data[CHUNK:]
    assert not incoming.accept(0, first, sha(second))  # data do not match their hash
    assert not incoming.accept(CHUNK, second, sha(second))  # not the next offset
    assert not incoming.accept(0, data + b"!", sha(data + b"!"))  # beyond the expected size
    assert incoming.next_offset == 0 and (tmp_path / "f.part").stat().st_size == 0
    assert incoming.accept(0, first, sha(first)) and incoming.next_offset == CHUNK
    with pytest.raises(TransferFailed, match="incomplete, 64 of 128 bytes"):
        incoming.complete()


def test_resume_drops_bytes_written_after_the_last_saved_offset(tmp_path):
    data = payload(3 * CHUNK)
    incoming = IncomingFile(tmp_path / "f", len(data), sha(data))
    incoming.accept(0, data[:CHUNK], sha(data[:CHUNK]))
    with open(tmp_path / "f.part", "ab") as part:  # a crash after the data, before the progress
        part.write(b"unverified")
    resumed = IncomingFile(tmp_path / "f", len(data), sha(data))
    assert resumed.next_offset == CHUNK and (tmp_path / "f.part").stat().st_size == CHUNK


def test_resume_restarts_when_the_part_is_shorter_than_the_saved_offset(tmp_path):
    data = payload(3 * CHUNK)
    incoming = IncomingFile(tmp_path / "f", len(data), sha(data))
    incoming.accept(0, data[:CHUNK], sha(data[:CHUNK]))
    os.truncate(tmp_path / "f.part", 10)
    assert IncomingFile(tmp_path / "f", len(data), sha(data)).next_offset == 0


def test_resume_restarts_when_the_expected_file_changed(tmp_path):
    data = payload(3 * CHUNK)
    incoming = IncomingFile(tmp_path / "f", len(data), sha(data))
    incoming.accept(0, data[:CHUNK], sha(data[:CHUNK]))
    other = payload(3 * CHUNK)[::-1]
    assert IncomingFile(tmp_path / "f", len(other), sha(other)).next_offset == 0
    assert IncomingFile(tmp_path / "f", len(data) + 1, sha(data)).next_offset == 0


@pytest.mark.parametrize(("size_bytes", "digest"), [(-1, "0" * 64), (3, "not-a-sha")])
def test_a_nonsense_description_is_refused(tmp_path, size_bytes, digest):
    with pytest.raises(TransferRefused):
        IncomingFile(tmp_path / "f", size_bytes, digest)
    assert not (tmp_path / "f.part").exists()


# --- the store boundary ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("request_path", "reason"),
    [
        ("../x", "'..' component"),
        ("/etc/passwd", "absolute path"),
        ("a/../../x", "'..' component"),
        ("..\\x", "backslash"),
        ("C:/Windows/win.ini", "drive letter"),
        ("proj/\0/x", "NUL byte"),
        ("", "non-empty"),
        ("link-out", "outside the store"),
        ("proj", "a folder"),
        ("proj/missing.rrd", "no such file"),
    ],
)
def test_requests_outside_the_store_are_refused(store, tmp_path, request_path, reason):
    outside = tmp_path / "secret.txt"
    outside.write_text("not for the server")
    (store / "link-out").symlink_to(outside)
    with pytest.raises(TransferRefused, match=re.escape(reason)) as refusal:
        resolve_in_store(store, request_path)
    assert "\n" not in str(refusal.value) and repr(request_path) in str(refusal.value)
    with pytest.raises(TransferRefused):
        read_chunk(store, request_path, 0, 1)


def test_path_in_store_allows_new_files_and_refuses_escapes_and_loops(store, tmp_path):
    assert path_in_store(store, f"{RECORDING}/K9.rrd") == (store / RECORDING / "K9.rrd").resolve()
    (store / "folder-out").symlink_to(tmp_path)
    with pytest.raises(TransferRefused, match="outside the store"):
        path_in_store(store, "folder-out/new.rrd")
    (store / "loop").symlink_to(store / "loop")
    with pytest.raises(TransferRefused, match="loop"):
        resolve_in_store(store, "loop")


def test_a_symlink_inside_the_store_to_a_file_inside_it_is_allowed(store):
    put(store, f"{RECORDING}/K1.rrd", b"abc")
    (store / "alias.rrd").symlink_to(store / RECORDING / "K1.rrd")
    assert resolve_in_store(store, "alias.rrd") == (store / RECORDING / "K1.rrd").resolve()


def test_describe_files_lists_the_recording_sorted_with_sizes_and_hashes(store, tmp_path):
    put(store, f"{RECORDING}/manifest.json", b"{}")
    put(store, f"{RECORDING}/K1.rrd", b"k1 bytes")
    put(store, f"{RECORDING}/extra/notes.txt", b"")
    put(store, "proj/S01/avenue/walk2/K1.rrd", b"another recording")
    assert describe_files(store, RECORDING) == [
        {"name": f"{RECORDING}/{name}", "size_bytes": len(data), "sha256": sha(data)}
        for name, data in [("K1.rrd", b"k1 bytes"), ("extra/notes.txt", b""),
                           ("manifest.json", b"{}")]
    ]


def test_describe_files_refuses_links_out_of_the_store_and_bad_folders(store, tmp_path):
    with pytest.raises(TransferRefused, match=re.escape("'..' component")):
        describe_files(store, "proj/../..")
    with pytest.raises(TransferRefused, match="not a recording folder"):
        describe_files(store, "proj/none")
    (tmp_path / "elsewhere").mkdir()
    (store / RECORDING / "outside-folder").symlink_to(tmp_path / "elsewhere")
    with pytest.raises(TransferRefused, match="symlinked folder"):
        describe_files(store, RECORDING)
    (store / RECORDING / "outside-folder").unlink()
    (store / RECORDING / "outside.txt").symlink_to(tmp_path / "secret.txt")
    (tmp_path / "secret.txt").write_text("secret")
    with pytest.raises(TransferRefused, match="outside the store"):
        describe_files(store, RECORDING)


def test_read_chunk_checks_its_bounds(store):
    name = put(store, f"{RECORDING}/K1.rrd", b"0123456789")
    assert read_chunk(store, name, 8, 2) == (b"89", sha(b"89"))
    for offset, size in [(-1, 2), (9, 2), (10, 1), (0, 0), (0, 1 << 30)]:
        with pytest.raises(TransferRefused, match=re.escape(repr(name))):
            read_chunk(store, name, offset, size)


# --- deletion on the client ---------------------------------------------------------------------


def test_a_client_file_is_deleted_only_with_the_sha256_the_server_verified(store, tmp_path):
    data = payload(2 * CHUNK)
    name = put(store, f"{RECORDING}/K1.rrd", data)
    with pytest.raises(TransferRefused, match="not deleted"):
        delete_after_server_verified(store, name, sha(b"something else"))
    assert (store / name).read_bytes() == data
    destination, _ = fetch(store, name, tmp_path / "server" / "K1.rrd")
    delete_after_server_verified(store, name, sha(destination.read_bytes()))
    assert not (store / name).exists() and destination.read_bytes() == data
