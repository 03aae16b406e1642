"""`kviz server`: the control computer's program. It answers the clients' clock exchanges,
keeps track of who is connected (a client silent for CLIENT_LOST_S is lost; when it speaks
again it has rejoined), starts and stops recordings on every client with the server's own
timestamps, logs every clock estimate, fetches the recordings in verified chunks, and keeps
each recording's manifest: recording -> transferring -> complete / partial / failed.

One thread owns the two ZeroMQ sockets (clients, control); long jobs (a transfer, waiting for
a stop) run in worker threads that hand their messages to it through a queue.
"""

from __future__ import annotations

import itertools
import json
import queue
import re
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import zmq

from capture import protocol
from capture.keys import secure_server_socket, start_authenticator
from capture.recorder import COMMIT_DELAY_S
from capture.sync_log import SyncLog
from capture.transfer import TransferFailed, TransferRefused, fetch_file, path_in_store
from kviz.errors import KvizError
from kviz.manifest import (
    Manifest,
    RecordingState,
    SensorEntry,
    read_manifest,
    write_manifest,
)
from kviz.store import check_name, utc_now_iso

CLIENT_LOST_S = 2.0
REPLY_TIMEOUT_S = 10.0
SERVER_CLOCK = "server clock (kviz capture server: time.time() on the control computer)"
DEFAULT_WARN_S = 0.002  # the paper's PTP figure


@dataclass(frozen=True)
class ServerConfig:
    store: Path
    bind: str = "127.0.0.1"
    port: int = 5555
    control_port: int = 5556
    keys: Path | None = None           # the keys folder of `kviz keys`; None: no CURVE
    warn_offset_s: float = DEFAULT_WARN_S
    live: str | None = None            # the live view: spawn, a viewer address, or a .rrd
    live_calibration: Path | None = None  # places the live clouds in the world


@dataclass
class ClientState:
    sensor_id: str
    last_seen_s: float
    lost: bool = False
    clock: dict = field(default_factory=dict)
    salvaged: list = field(default_factory=list)
    holdings: dict[str, dict] = field(default_factory=dict)  # recording -> its state there
    warned: bool = False


@dataclass
class ActiveRecording:
    relative: str
    recording_id: str
    t_start_s: float
    sensors: list[str]
    t_stop_s: float | None = None
    statuses: dict[str, dict] = field(default_factory=dict)
    lost: set[str] = field(default_factory=set)
    sync_log: SyncLog | None = None


class CaptureServer:
    def __init__(self, config: ServerConfig, log=print):
        self.config = config
        self.store = Path(config.store)
        self.log = log
        self.clients: dict[str, ClientState] = {}
        self.recording: ActiveRecording | None = None
        # (channel, peer identity, frames) for the loop thread to send
        self._outbox: queue.Queue[tuple[str, bytes, list[bytes]]] = queue.Queue()
        self._waiting: dict[str, queue.Queue] = {}
        self._request_ids = itertools.count(1)
        self._lock = threading.Lock()
        self.ready = threading.Event()
        self.live = None

    # --- the loop ----------------------------------------------------------------------------

    def run(self, stop: threading.Event) -> None:
        context = zmq.Context()
        authenticator = None
        if self.config.keys is not None:
            authenticator = start_authenticator(context, self.config.keys)
        clients = self._bind(context, self.config.port)
        control = self._bind(context, self.config.control_port)
        poller = zmq.Poller()
        poller.register(clients, zmq.POLLIN)
        poller.register(control, zmq.POLLIN)
        sockets = {"clients": clients, "control": control}
        self.live = self._open_live()
        self.ready.set()
        try:
            while not stop.is_set():
                for socket, _ in poller.poll(5):
                    if socket is clients:
                        self._from_client(clients)
                    else:
                        self._from_control(control)
                self._flush_outbox(sockets)
                self._check_clients()
        finally:
            if self.recording and self.recording.sync_log:
                self.recording.sync_log.close()
            if self.live is not None:
                self.live.close()
            clients.close(linger=0)
            control.close(linger=0)
            if authenticator is not None:
                authenticator.stop()
            context.term()

    def _open_live(self):
        if self.config.live is None:
            return None
        from capture.live_view import LiveView, open_live_recording

        poses = None
        if self.config.live_calibration is not None:
            from kviz.calibration_file import read_calibration

            calibration = read_calibration(self.config.live_calibration)
            poses = {s: c.world_from_sensor for s, c in calibration.sensors.items()}
        return LiveView(open_live_recording(self.config.live), poses)

    def _bind(self, context, port: int):
        socket = context.socket(zmq.ROUTER)
        socket.setsockopt(zmq.ROUTER_MANDATORY, 0)
        if self.config.keys is not None:
            secure_server_socket(socket, self.config.keys)
        try:
            socket.bind(f"tcp://{self.config.bind}:{port}")
        except zmq.ZMQError as error:
            raise KvizError(f"cannot listen on {self.config.bind}:{port}: {error}") from None
        return socket

    def _flush_outbox(self, sockets) -> None:
        while True:
            try:
                channel, identity, frames = self._outbox.get_nowait()
            except queue.Empty:
                return
            sockets[channel].send_multipart([identity, *frames])

    def send(self, sensor_id: str, kind: str, blob=None, **fields) -> None:
        self._outbox.put(("clients", sensor_id.encode(), protocol.encode(kind, blob, **fields)))

    # --- clients -----------------------------------------------------------------------------

    def _from_client(self, socket) -> None:
        identity, *frames = socket.recv_multipart()
        received_s = time.time()
        sensor_id = identity.decode(errors="replace")
        try:
            message = protocol.decode(frames)
        except protocol.ProtocolError as error:
            self.log(f"{sensor_id}: ignored a message: {error}")
            return
        if message.kind == protocol.SYNC_REQUEST:
            # Answered here and now: the reply's t3 must be as close to t2 as possible.
            socket.send_multipart([identity, *protocol.encode(
                protocol.SYNC_REPLY, t1=message["t1"], t2=received_s, t3=time.time())])
        self._seen(sensor_id, received_s)
        handler = {
            protocol.HELLO: self._on_hello, protocol.CLOCK_REPORT: self._on_clock_report,
            protocol.STOPPED: self._on_stopped, protocol.STARTED: self._on_started,
            protocol.LIVE: self._on_live,
        }.get(message.kind)
        if handler is not None:
            handler(sensor_id, message)
        elif message.kind in (protocol.FILES, protocol.CHUNK, protocol.FAILED):
            waiting = self._waiting.get(str(message.get("request_id")))
            if waiting is not None:
                waiting.put(message)
            elif message.kind == protocol.FAILED:
                self.log(f"{sensor_id}: {message['message']}")

    def _seen(self, sensor_id: str, now_s: float) -> None:
        with self._lock:
            client = self.clients.get(sensor_id)
            if client is None:
                return
            if client.lost:
                client.lost = False
                self.log(f"{sensor_id}: rejoined")
            client.last_seen_s = now_s

    def _on_hello(self, sensor_id: str, message: protocol.Message) -> None:
        with self._lock:
            known = sensor_id in self.clients
            self.clients[sensor_id] = ClientState(
                sensor_id, time.time(), salvaged=message.get("salvaged", []),
                holdings={h["recording"]: h for h in message.get("holdings", [])})
        self.log(f"{sensor_id}: {'rejoined' if known else 'joined'}")
        self.send(sensor_id, protocol.WELCOME, server_time_s=time.time())

    def _on_clock_report(self, sensor_id: str, message: protocol.Message) -> None:
        client = self.clients.get(sensor_id)
        if client is None:
            return
        client.clock = dict(message.fields)
        warning = clock_warning(message.fields, self.config.warn_offset_s)
        if warning and not client.warned:
            client.warned = True
            self.log(f"warning: {sensor_id}: {warning}")
        if self.live is not None:
            self.live.clock(sensor_id, message["at_server_s"], message["offset_s"],
                            message["round_trip_s"])
        recording = self.recording
        if recording is not None and recording.sync_log is not None:
            recording.sync_log.log(sensor_id, message["at_server_s"], message["offset_s"],
                                   message["round_trip_s"])

    def _on_live(self, sensor_id: str, message: protocol.Message) -> None:
        if self.live is None or sensor_id not in self.clients:
            return
        try:
            self.live.frame(sensor_id, message["server_s"], message["joints_m"],
                            message["states"], message.blob)
        except (KeyError, ValueError) as error:
            self.log(f"{sensor_id}: a live frame not shown: {error}")

    def _on_started(self, sensor_id: str, message: protocol.Message) -> None:
        self.log(f"{sensor_id}: recording {message['recording']}")

    def _on_stopped(self, sensor_id: str, message: protocol.Message) -> None:
        client = self.clients.get(sensor_id)
        if client is not None:
            client.holdings[message["recording"]] = {
                "recording": message["recording"], "state": message["state"],
                "frames": message["frames"]}
        recording = self.recording
        if recording is not None and message["recording"] == recording.relative:
            recording.statuses[sensor_id] = dict(message.fields)

    def _check_clients(self) -> None:
        now_s = time.time()
        with self._lock:
            for client in self.clients.values():
                if not client.lost and now_s - client.last_seen_s > CLIENT_LOST_S:
                    client.lost = True
                    self.log(f"{client.sensor_id}: lost (silent for {CLIENT_LOST_S:.0f} s)")
                    if self.recording is not None:
                        self.recording.lost.add(client.sensor_id)

    def connected(self) -> list[str]:
        with self._lock:
            return sorted(s for s, c in self.clients.items() if not c.lost)

    # --- control -----------------------------------------------------------------------------

    def _from_control(self, socket) -> None:
        identity, *frames = socket.recv_multipart()
        target = ("control", identity)
        try:
            message = protocol.decode(frames)
            if message.kind != protocol.CONTROL:
                raise protocol.ProtocolError(f"expected a control message, got {message.kind}")
        except protocol.ProtocolError as error:
            self._reply(target, ok=False, error=str(error))
            return
        command = message.get("command")
        job = {"status": self.status, "start": self.start_recording,
               "stop": self.stop_recording, "fetch": self.fetch_recording,
               "list": self.list_store}.get(command)
        if job is None:
            self._reply(target, ok=False, error=f"unknown command {command!r}")
            return
        arguments = message.get("arguments", {})
        threading.Thread(target=self._run_job, args=(target, job, arguments), daemon=True,
                         name=f"control {command}").start()

    def _run_job(self, target: tuple[str, bytes], job, arguments: dict) -> None:
        try:
            self._reply(target, ok=True, result=job(**arguments))
        except (KvizError, TransferFailed, TransferRefused, ValueError, TypeError) as error:
            self._reply(target, ok=False, error=str(error))

    def _reply(self, target: tuple[str, bytes], **fields) -> None:
        self._outbox.put((*target, protocol.encode(protocol.REPLY, **fields)))

    def status(self) -> dict:
        with self._lock:
            clients = {s: {"connected": not c.lost, "clock": c.clock, "salvaged": c.salvaged}
                       for s, c in sorted(self.clients.items())}
        recording = self.recording
        return {"clients": clients,
                "recording": None if recording is None else recording.relative}

    def start_recording(self, project: str, subject: str, session: str, name: str) -> dict:
        if self.recording is not None:
            raise KvizError(f"already recording {self.recording.relative}")
        sensors = self.connected()
        if not sensors:
            raise KvizError("no client is connected")
        parts = [check_name(project, "project"), check_pseudonym(subject),
                 check_name(session, "session"), check_name(name, "recording")]
        relative = "/".join(parts)
        folder = self.store / relative
        if folder.exists():
            raise KvizError(f"{folder}: exists already; choose another recording name")
        folder.mkdir(parents=True)
        recording_id = str(uuid.uuid4())
        t_start_s = time.time()
        recording = ActiveRecording(relative, recording_id, t_start_s, sensors,
                                    sync_log=SyncLog(folder / "sync.rrd", recording_id))
        write_manifest(folder, Manifest(
            recording=name, recording_id=recording_id, state=RecordingState.RECORDING,
            sensors={}, created_utc=utc_now_iso(), clock=SERVER_CLOCK, subject=subject,
            source="kviz capture server", notes=(f"sensors: {', '.join(sensors)}",)))
        self.recording = recording
        for sensor_id in sensors:
            self.send(sensor_id, protocol.START, recording=relative, recording_id=recording_id,
                      t_start_s=t_start_s)
        return {"recording": relative, "t_start_s": t_start_s, "sensors": sensors}

    def stop_recording(self, wait_s: float = 5.0) -> dict:
        recording = self.recording
        if recording is None:
            raise KvizError("nothing is being recorded")
        recording.t_stop_s = time.time()
        for sensor_id in recording.sensors:
            self.send(sensor_id, protocol.STOP, recording=recording.relative,
                      t_stop_s=recording.t_stop_s)
        deadline = time.monotonic() + wait_s + COMMIT_DELAY_S
        while time.monotonic() < deadline:
            if all(s in recording.statuses or s in recording.lost for s in recording.sensors):
                break
            time.sleep(0.05)
        self.recording = None
        recording.sync_log.close()
        missing = [s for s in recording.sensors if s not in recording.statuses]
        self._note_stop(recording, missing)
        return {"recording": recording.relative, "t_start_s": recording.t_start_s,
                "t_stop_s": recording.t_stop_s, "stopped": recording.statuses,
                "missing": missing}

    def _note_stop(self, recording: ActiveRecording, missing: list[str]) -> None:
        folder = self.store / recording.relative
        manifest = read_manifest(folder)
        notes = [*manifest.notes, f"t_start_s = {recording.t_start_s!r}, "
                 f"t_stop_s = {recording.t_stop_s!r} (server clock)"]
        notes += [f"{s}: did not report the end of its recording (lost or stopped)"
                  for s in missing]
        write_manifest(folder, Manifest(**{**manifest.__dict__, "notes": tuple(notes)}),
                       replace=True)

    def fetch_recording(self, recording: str) -> dict:
        """Every connected client's files of a recording, verified, into the store; the
        manifest says what arrived."""
        folder = path_in_store(self.store, recording)
        manifest = read_manifest(folder)
        write_manifest(folder, manifest.with_state(RecordingState.TRANSFERRING), replace=True)
        entries, notes, partial = dict(manifest.sensors), list(manifest.notes), False
        expected = _expected_sensors(manifest)
        for sensor_id in expected:
            try:
                entry, sensor_partial = self._fetch_sensor(sensor_id, recording, folder)
            except (KvizError, TransferFailed) as error:
                notes.append(f"{sensor_id}: not fetched: {error}")
                partial = True
                continue
            entries[sensor_id] = entry
            partial |= sensor_partial
        # the latest clock summary, not one per fetch
        notes = [n for n in notes if not any(n.startswith(_clock_note_start(s)) for s in expected)]
        notes += clock_notes(self.clients, expected)
        state = (RecordingState.FAILED if not entries else
                 RecordingState.PARTIAL if partial or set(expected) - set(entries)
                 else RecordingState.COMPLETE)
        final = Manifest(**{**manifest.__dict__, "sensors": entries, "state": state,
                            "notes": tuple(notes)})
        write_manifest(folder, final, replace=True)
        return {"recording": recording, "state": state.value, "sensors": sorted(entries)}

    def _fetch_sensor(self, sensor_id: str, recording: str, folder: Path):
        if sensor_id not in self.connected():
            raise KvizError("the client is not connected")
        listing = self._ask(sensor_id, protocol.LIST_FILES, recording=recording)
        files = {Path(f["name"]).name: f for f in listing["files"]}
        rrd, status_file = files.get(f"{sensor_id}.rrd"), files.get(f"{sensor_id}.state.json")
        if rrd is None or status_file is None:
            raise KvizError(f"the client has no {sensor_id}.rrd for {recording}")
        for described in (status_file, rrd):
            self._fetch_one(sensor_id, described, folder / Path(described["name"]).name)
        status = json.loads((folder / f"{sensor_id}.state.json").read_text())
        entry = SensorEntry(file=f"{sensor_id}.rrd", size_bytes=rrd["size_bytes"],
                            sha256=rrd["sha256"], frames=status["frames"],
                            t_first_s=status["first_frame_server_s"],
                            t_last_s=status["last_frame_server_s"],
                            clock_offset_s=self.clients[sensor_id].clock.get("offset_s"),
                            state=status["state"])
        return entry, status["state"] != "complete"

    def _fetch_one(self, sensor_id: str, described: dict, destination: Path) -> Path:
        def request_chunk(offset: int, size: int) -> tuple[bytes, str]:
            reply = self._ask(sensor_id, protocol.READ_CHUNK, name=described["name"],
                              offset=offset, size=size)
            return reply.blob or b"", reply["sha256"]

        return fetch_file(request_chunk, destination, described["size_bytes"],
                          described["sha256"])

    def _ask(self, sensor_id: str, kind: str, **fields) -> protocol.Message:
        request_id = str(next(self._request_ids))
        answers: queue.Queue = queue.Queue()
        self._waiting[request_id] = answers
        try:
            self.send(sensor_id, kind, request_id=request_id, **fields)
            try:
                answer = answers.get(timeout=REPLY_TIMEOUT_S)
            except queue.Empty:
                raise TransferFailed(f"{sensor_id}: no answer to {kind} within "
                                     f"{REPLY_TIMEOUT_S:.0f} s") from None
        finally:
            self._waiting.pop(request_id, None)
        if answer.kind == protocol.FAILED:
            raise TransferFailed(f"{sensor_id}: {answer['message']}")
        return answer

    def list_store(self) -> dict:
        from capture.store_index import index_store

        with self._lock:
            holdings = {s: dict(c.holdings) for s, c in self.clients.items()}
        return index_store(self.store, holdings)


def clock_warning(report: dict, threshold_s: float) -> str | None:
    """Corrected clocks warn when the correction is uncertain; a trusted (PTP/chrony) clock,
    not corrected, warns when it is off."""
    if report.get("trusting"):
        offset_s = abs(report["offset_s"])
        return (f"trusted clock off by {offset_s * 1e3:.2f} ms (> {threshold_s * 1e3:.1f} ms)"
                if offset_s > threshold_s else None)
    uncertainty_s = report.get("uncertainty_s", report["round_trip_s"] / 2)
    return (f"clock uncertain by {uncertainty_s * 1e3:.2f} ms (> {threshold_s * 1e3:.1f} ms)"
            if uncertainty_s > threshold_s else None)


def clock_notes(clients: dict[str, ClientState], sensors: list[str]) -> list[str]:
    """The manifest's summary of each client's clock at the fetch."""
    notes = []
    for sensor_id in sensors:
        clock = clients[sensor_id].clock if sensor_id in clients else {}
        if not clock:
            continue
        mode = "trusted (PTP/chrony)" if clock.get("trusting") else "corrected"
        notes.append(f"{_clock_note_start(sensor_id)} {mode}: offset {clock['offset_s']:+.6f} "
                     f"s, drift {clock['drift_ppm']:+.1f} ppm, uncertainty "
                     f"{clock.get('uncertainty_s', 0.0) * 1e3:.3f} ms, "
                     f"{clock['n_samples']} exchanges")
    return notes


def _clock_note_start(sensor_id: str) -> str:
    """How a sensor's clock note begins (clock_notes), so that a new fetch replaces it."""
    return f"{sensor_id} clock,"


PSEUDONYM = re.compile(r"[A-Za-z]{1,8}-?[0-9]{1,6}")


def check_pseudonym(subject: str) -> str:
    """Subject ids are pseudonyms (a few letters and a number: S01, P-0042), never names:
    the store's paths and every file's metadata carry them."""
    if not PSEUDONYM.fullmatch(subject):
        raise KvizError(f"subject {subject!r} is not a pseudonym: use a code such as S01 "
                        "(letters, then digits), never a name")
    return subject


def _expected_sensors(manifest: Manifest) -> list[str]:
    for note in manifest.notes:
        if note.startswith("sensors: "):
            return [s.strip() for s in note.removeprefix("sensors: ").split(",") if s.strip()]
    return manifest.sensor_ids()
