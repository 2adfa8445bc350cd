"""MAVLink FTP server (FILE_TRANSFER_PROTOCOL, mavlink.io's FTP spec), read-only, as PX4's
mavlink_ftp module answers: pure protocol logic, no sockets (the GCS routing carries payloads).

Contract: `FtpServer.handle(who, payload)` takes one request payload (the message's 251
`payload` bytes) from requester `who` and returns the reply payloads, at once, to that
requester only; `FtpServer.burst(budget)` gives the next packets of running burst reads
(called from the loop's housekeeping, a few packets per call, so a download never holds the
loop). Every request gets an answer: an ACK, or a NAK with the spec's error code:

- OpenFileRO, ReadFile, BurstReadFile, ListDirectory, TerminateSession, ResetSessions,
  CalcFileCRC32 and None (always ACKed) are served; a missing path is a NAK FileNotFound;
- every write (CreateFile, WriteFile, RemoveFile, CreateDirectory, RemoveDirectory,
  OpenFileWO, TruncateFile, Rename) is a NAK FileProtected: this server is read-only;
- any other opcode is a NAK UnknownCommand; a size above 239 a NAK InvalidDataSize.

Sequence numbers: a reply carries the request's seq + 1 (burst packets count on from there);
a re-sent request (byte-identical to the requester's previous one, within `RESEND_S`) gets
the previous reply again without being executed twice (PX4 does this by seq alone).

Paths are confined to the `Tree` served: "/"-separated, leading "/" optional (mftp:// URIs
have none), "." ignored, any ".." component refused (FileNotFound), and a disk folder is only
ever reached through its mount (resolved paths must stay under it: no symlink escape).
"""

from __future__ import annotations

import errno
import io
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

from quadsil.ftp_wire import (  # noqa: F401 (re-exported: the protocol's names)
    ACK,
    BURST,
    CRC32,
    CREATE,
    ERR_EOF,
    ERR_EXISTS,
    ERR_FAIL,
    ERR_FAIL_ERRNO,
    ERR_INVALID_SESSION,
    ERR_INVALID_SIZE,
    ERR_NO_SESSIONS,
    ERR_NOT_FOUND,
    ERR_PROTECTED,
    ERR_UNKNOWN_COMMAND,
    LIST,
    MAX_DATA,
    MKDIR,
    NAK,
    NONE,
    OPEN_RO,
    OPEN_WO,
    PAYLOAD_LEN,
    READ,
    REMOVE,
    RENAME,
    RESET,
    RMDIR,
    TERMINATE,
    TRUNCATE,
    WRITE,
    WRITE_OPS,
    Payload,
    crc32_mavlink,
)

MAX_SESSIONS = 4  # PX4 has one per link; a few let two clients on one link both download
SESSION_IDLE_S = 10.0  # PX4: a session without activity for 10 s is closed
BURST_CHUNK = 35_000  # bytes per burst before burst_complete (PX4's empirical chunk)
RESEND_S = 5.0


class FtpError(Exception):
    """A NAK: the spec's error code, and errno for ERR_FAIL_ERRNO."""

    def __init__(self, code: int, err: int = 0) -> None:
        super().__init__(code, err)
        self.code, self.err = code, err


# --- what is served -------------------------------------------------------------------------


def split_path(path: str) -> tuple[str, ...]:
    """'/a/./b/' -> ('a', 'b'); FtpError(FileNotFound) for '..' (nothing lies above the root)."""
    parts = tuple(p for p in path.split("/") if p not in ("", "."))
    if ".." in parts or any("\\" in p for p in parts):
        raise FtpError(ERR_NOT_FOUND)
    return parts


@dataclass
class Tree:
    """The served file tree: in-memory files (bytes, or a function building them), files
    built from a query string, and disk folders mounted at virtual paths. Nothing else of the
    host is reachable."""

    files: dict[tuple[str, ...], bytes | Callable[[], bytes]] = field(default_factory=dict)
    mounts: dict[tuple[str, ...], Path] = field(default_factory=dict)
    queried: dict[tuple[str, ...], Callable[[str], bytes]] = field(default_factory=dict)

    def add_file(self, path: str, content: bytes | Callable[[], bytes]) -> None:
        self.files[split_path(path)] = content

    def add_queried(self, path: str, build: Callable[[str], bytes]) -> None:
        """A file built when opened as `path` or `path?query` (ArduPilot's @PARAM files):
        `build(query)` gives its bytes, or ValueError for a query it refuses (FileNotFound).
        Not listed (ArduPilot does not list its @ files either)."""
        self.queried[split_path(path)] = build

    def mount(self, path: str, folder: Path) -> None:
        self.mounts[split_path(path)] = Path(folder)

    def _disk(self, parts: tuple[str, ...]) -> Path | None:
        for at, folder in self.mounts.items():
            if parts[: len(at)] == at:
                root = folder.resolve()
                p = root.joinpath(*parts[len(at) :]).resolve()
                if p == root or root in p.parents:
                    return p
                raise FtpError(ERR_NOT_FOUND)  # a symlink pointing out of the mount
        return None

    def open(self, parts: tuple[str, ...]) -> tuple[BinaryIO, int]:
        """(readable file, size) of a file; FtpError when it is missing or a folder."""
        if parts:
            base, _, query = parts[-1].partition("?")
            build = self.queried.get((*parts[:-1], base))
            if build is not None:
                try:
                    data = build(query)
                except ValueError:
                    raise FtpError(ERR_NOT_FOUND) from None
                return io.BytesIO(data), len(data)
        content = self.files.get(parts)
        if content is not None:
            data = content() if callable(content) else content
            return io.BytesIO(data), len(data)
        p = self._disk(parts)
        if p is None or not p.exists():
            if self._is_virtual_dir(parts):
                raise FtpError(ERR_FAIL_ERRNO, errno.EISDIR)
            raise FtpError(ERR_NOT_FOUND)
        if p.is_dir():
            raise FtpError(ERR_FAIL_ERRNO, errno.EISDIR)
        try:
            f = p.open("rb")
        except OSError as e:
            raise FtpError(ERR_FAIL_ERRNO, (e.errno or errno.EIO) & 0xFF) from None
        size = p.stat().st_size
        return f, size

    def _is_virtual_dir(self, parts: tuple[str, ...]) -> bool:
        n = len(parts)
        return any(k[:n] == parts and len(k) > n for k in (*self.files, *self.mounts))

    def listing(self, parts: tuple[str, ...]) -> list[tuple[str, str, int]]:
        """Entries of a folder, sorted: (kind 'F' | 'D', name, size); FtpError when missing."""
        out: dict[str, tuple[str, str, int]] = {}
        n = len(parts)
        for k, content in self.files.items():
            if k[:n] == parts and len(k) > n:
                if len(k) == n + 1:
                    size = len(content() if callable(content) else content)
                    out[k[n]] = ("F", k[n], size)
                else:
                    out.setdefault(k[n], ("D", k[n], 0))
        for k in self.mounts:
            if k[:n] == parts and len(k) > n:
                out.setdefault(k[n], ("D", k[n], 0))
        p = self._disk(parts)
        if p is not None and p.is_dir():
            try:
                for child in p.iterdir():
                    if child.is_symlink():
                        continue
                    if child.is_dir():
                        out[child.name] = ("D", child.name, 0)
                    elif child.is_file():
                        out[child.name] = ("F", child.name, child.stat().st_size)
            except OSError as e:
                raise FtpError(ERR_FAIL_ERRNO, (e.errno or errno.EIO) & 0xFF) from None
        elif not out and n:
            raise FtpError(ERR_NOT_FOUND)  # missing, or a file
        return [out[k] for k in sorted(out)]


# --- the server -----------------------------------------------------------------------------


@dataclass
class Session:
    owner: Any
    file: BinaryIO
    size: int
    last_used: float
    burst_offset: int | None = None  # None: no burst running
    burst_seq: int = 0
    burst_sent: int = 0


class FtpServer:
    """Sessions, replies and bursts for one link (PX4 runs one FTP server per MAVLink link).
    `who` is any hashable naming the requester (system, component, address)."""

    def __init__(self, tree: Tree, clock: Callable[[], float]) -> None:
        self.tree = tree
        self.clock = clock
        self.sessions: dict[int, Session] = {}
        self._last: dict[Any, tuple[bytes, float, list[bytes]]] = {}
        self.requests = 0
        self.naks = 0

    # One request -> its replies (bursts: the first packets come from burst()).
    def handle(self, who: Any, raw: bytes) -> list[bytes]:
        self.requests += 1
        now = self.clock()
        key = bytes(raw).ljust(PAYLOAD_LEN, b"\0")[:PAYLOAD_LEN]
        last = self._last.get(who)
        if last is not None and last[0] == key and now - last[1] < RESEND_S and last[2]:
            return list(last[2])  # our reply was lost and the request re-sent
        req = Payload.parse(key)
        try:
            replies = self._dispatch(who, req, now)
        except FtpError as e:
            replies = [self._nak(req, e.code, e.err)]
        # A burst's packets are streamed (not cached): a re-sent burst request restarts it.
        self._last[who] = (key, now, replies)
        if len(self._last) > 64:  # clients come and go; keep the newest
            self._last.pop(next(iter(self._last)))
        return replies

    def _dispatch(self, who: Any, req: Payload, now: float) -> list[bytes]:
        if req.size > MAX_DATA:
            raise FtpError(ERR_INVALID_SIZE)
        op = req.opcode
        if op == NONE:
            return [self._ack(req)]
        if op in WRITE_OPS:
            raise FtpError(ERR_PROTECTED)
        if op == RESET:
            for sid in [s for s, v in self.sessions.items() if v.owner == who]:
                self._close(sid)
            return [self._ack(req)]
        if op == TERMINATE:
            self._session(who, req, now)
            self._close(req.session)
            return [self._ack(req)]
        if op == LIST:
            return [self._ack(req, self._list(req))]
        if op == OPEN_RO:
            return [self._open(who, req, now)]
        if op == READ:
            s = self._session(who, req, now)
            if req.offset >= s.size:
                raise FtpError(ERR_EOF)
            s.file.seek(req.offset)
            data = s.file.read(min(req.size, MAX_DATA, s.size - req.offset))
            return [self._ack(req, data)]
        if op == BURST:
            s = self._session(who, req, now)
            if req.offset >= s.size:
                raise FtpError(ERR_EOF)
            s.burst_offset, s.burst_seq, s.burst_sent = req.offset, req.seq + 1, 0
            return []
        if op == CRC32:
            f, _ = self.tree.open(split_path(req.path()))
            with f:
                crc = 0
                while chunk := f.read(65536):
                    crc = crc32_mavlink(chunk, crc)
            return [self._ack(req, struct.pack("<I", crc))]
        raise FtpError(ERR_UNKNOWN_COMMAND)

    def _open(self, who: Any, req: Payload, now: float) -> bytes:
        self._expire(now)
        if len(self.sessions) >= MAX_SESSIONS:
            raise FtpError(ERR_NO_SESSIONS)
        f, size = self.tree.open(split_path(req.path()))
        # The session id the client put in its request when free (ArduPilot's way; MAVProxy
        # 1.8.75 routes each reply to its operation by that id and drops any other), else the
        # lowest free one (PX4 answers 0; MAVSDK and QGroundControl use what the ACK says).
        sid = req.session
        if sid in self.sessions:
            sid = min(set(range(256)) - set(self.sessions))
        self.sessions[sid] = Session(who, f, size, now)
        return self._ack(req, struct.pack("<I", size), session=sid)

    def _list(self, req: Payload) -> bytes:
        entries = self.tree.listing(split_path(req.path()))[req.offset :]
        if not entries:
            raise FtpError(ERR_EOF)
        out = b""
        for kind, name, size in entries:
            text = (f"{name}\t{size}" if kind == "F" else name).encode()
            item = kind.encode() + text + b"\0"
            if len(out) + len(item) > MAX_DATA:
                break
            out += item
        return out

    def _session(self, who: Any, req: Payload, now: float) -> Session:
        s = self.sessions.get(req.session)
        if s is None or s.owner != who:
            raise FtpError(ERR_INVALID_SESSION)
        s.last_used = now
        return s

    def _close(self, sid: int) -> None:
        s = self.sessions.pop(sid, None)
        if s is not None:
            s.file.close()

    def _expire(self, now: float) -> None:
        for sid in [k for k, s in self.sessions.items() if now - s.last_used > SESSION_IDLE_S]:
            self._close(sid)

    def close(self) -> None:
        for sid in list(self.sessions):
            self._close(sid)

    # Burst reads: packets of running bursts, at most `budget`; (who, payload) each.
    def burst(self, budget: int) -> Iterator[tuple[Any, bytes]]:
        now = self.clock()
        self._expire(now)
        for sid, s in list(self.sessions.items()):
            while s.burst_offset is not None and budget > 0:
                budget -= 1
                s.last_used = now
                yield s.owner, self._burst_packet(sid, s)

    def _burst_packet(self, sid: int, s: Session) -> bytes:
        p = Payload(seq=s.burst_seq, session=sid, req_opcode=BURST, offset=s.burst_offset or 0)
        s.burst_seq = (s.burst_seq + 1) & 0xFFFF
        if p.offset >= s.size:
            s.burst_offset = None
            self.naks += 1
            p.opcode, p.size, p.data = NAK, 1, bytes([ERR_EOF])
            return p.pack()
        s.file.seek(p.offset)
        data = s.file.read(min(MAX_DATA, s.size - p.offset))
        p.opcode, p.size, p.data = ACK, len(data), data
        s.burst_offset = p.offset + len(data)
        s.burst_sent += len(data)
        if s.burst_sent >= BURST_CHUNK and s.burst_offset < s.size:
            p.burst_complete = 1  # the client asks for the next chunk (as from PX4)
            s.burst_offset = None
        return p.pack()

    # Replies echo the request's session and offset, as PX4's (it answers in the request's buffer).
    def _ack(self, req: Payload, data: bytes = b"", *, session: int | None = None) -> bytes:
        return Payload(
            seq=req.seq + 1,
            session=req.session if session is None else session,
            opcode=ACK,
            size=len(data),
            req_opcode=req.opcode,
            offset=req.offset,
            data=data,
        ).pack()

    def _nak(self, req: Payload, code: int, err: int = 0) -> bytes:
        self.naks += 1
        data = bytes([code, err]) if code == ERR_FAIL_ERRNO else bytes([code])
        return Payload(
            seq=req.seq + 1,
            session=req.session,
            opcode=NAK,
            size=len(data),
            req_opcode=req.opcode,
            offset=req.offset,
            data=data,
        ).pack()
