"""`fsurf serve`: one warm process that runs the one-shot commands, so that a new `fsurf render` skips start-up.

A new process spends about a second before it marches a ray: importing numba and NumPy and
loading the compiled marcher from numba's cache. Another process cannot avoid that cost; a
process that stays can pay it once. `fsurf serve` starts one and waits on a Unix socket.
`fsurf render`, `run`, `mesh`, `animate` and `sample` look for that socket first. If it is
there, they send it their arguments, folder and environment, and print what it sends back.
The client imports neither numba nor sympy. Without a server they run as before.

A server runs a client's command only if both would run the same code with the same
settings. The socket's name is a digest of fsurf's version, its source files (their
sizes and times), the Python executable, and the environment read when modules are
imported (FSURF_*, NUMBA_*, the cache folders). So a client never reaches a server with
other code, another cache or other thread settings. For each command the server moves to
the client's folder and takes the client's whole environment, then restores its own. It
runs one command at a time. Ctrl-C in the client stops the command in the server, as it
would in the client's own process. The server waits for the stopped command to finish
before the client exits, so no file is written after the client has gone. With
FSURF_SERVER=0 the client never asks a server.

This module's client half imports only the standard library; the server imports fsurf's
renderer when it starts.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path

from fsurf.version import __version__

COMMANDS = ("render", "run", "mesh", "animate", "sample")  # one-shot commands that read no standard input
SWITCH = "FSURF_SERVER"  # "0": never ask a server
IDLE_MINUTES = 30.0
BUSY_SECONDS = 1.0  # a server that has not taken a command within this is running another's
_KEYED_ENV = ("FSURF_", "NUMBA_", "XDG_CACHE_HOME", "HOME", "PYTHONPATH")  # what imports and caches read


def _sources() -> list[Path]:
    package = Path(__file__).resolve().parent.parent
    files = [p for p in package.rglob("*") if p.suffix in (".py", ".lark")]
    grammar = package.parent / "grammar"  # an editable install reads the grammar from the repository
    if grammar.is_dir():
        files += grammar.glob("*.lark")
    return sorted(files)


def key() -> str:
    """What the client and the server must share: fsurf's code, the Python that runs it, import-time settings."""
    digest = hashlib.sha256(f"{__version__}\0{sys.executable}\0{sys.version}".encode())
    for path in _sources():
        stat = path.stat()
        digest.update(f"\0{path}\0{stat.st_size}\0{stat.st_mtime_ns}".encode())
    for name in sorted(os.environ):
        if name != SWITCH and name.startswith(_KEYED_ENV):
            digest.update(f"\0{name}={os.environ[name]}".encode())
    return digest.hexdigest()[:24]


def _folder() -> Path:
    return Path(tempfile.gettempdir()) / f"fsurf-{os.getuid()}"


def socket_path() -> Path:
    """The socket of a server for this code and these settings (a short path: Unix sockets allow 107 bytes)."""
    return _folder() / f"{key()}.sock"


def _private_folder() -> Path:
    """The sockets' folder, made for this user alone; refused if someone else made it or can write to it."""
    folder = _folder()
    folder.mkdir(mode=0o700, exist_ok=True)
    stat = folder.lstat()
    if stat.st_uid != os.getuid() or stat.st_mode & 0o077 or not folder.is_dir() or folder.is_symlink():
        raise OSError(f"{folder} is not a private folder of this user")
    return folder


# --- the client ------------------------------------------------------------------------------------------


def wanted(argv: list[str]) -> bool:
    """Whether this command line may go to a server: a one-shot command, no help, nothing read from stdin."""
    if not argv or argv[0] not in COMMANDS or os.environ.get(SWITCH) == "0" or not hasattr(socket, "AF_UNIX"):
        return False
    return not any(arg in ("-h", "--help", "-") for arg in argv[1:])


def connect(path: Path | None = None) -> socket.socket | None:
    """A connection to the server at `path` (default: this code's), or None when there is none (or a dead
    one left its socket)."""
    try:
        path = socket_path() if path is None else path
        if not path.exists():
            return None
        client = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        client.connect(str(path))
        return client
    except OSError:
        return None


def _send(sock: socket.socket, message: dict) -> None:
    sock.sendall(json.dumps(message).encode() + b"\n")


class _Lines:
    """The JSON lines a socket sends, one dict at a time; an interrupted read loses nothing."""

    def __init__(self, sock: socket.socket):
        self.sock, self.buffer = sock, b""

    def __iter__(self):
        return self

    def __next__(self) -> dict:
        while b"\n" not in self.buffer:
            chunk = self.sock.recv(65536)
            if not chunk:
                raise StopIteration
            self.buffer += chunk
        line, self.buffer = self.buffer.split(b"\n", 1)
        return json.loads(line)


def ask(sock: socket.socket, argv: list[str]) -> int | None:
    """Run `fsurf ARGV` in the server and relay what it prints; its exit status is ours (None: not sent).

    Ctrl-C asks the server to stop the command and waits for it to say it has (so no file
    appears after we exit); a second Ctrl-C leaves at once.
    """
    request = {
        "argv": argv,
        "cwd": os.getcwd(),
        "env": dict(os.environ),
        "tty": [_isatty(sys.stdout), _isatty(sys.stderr)],
    }
    replies, interrupts = _Lines(sock), 0
    with sock:
        try:
            _send(sock, request)
        except OSError:  # the server went between connect and now: the command runs here instead
            return None
        try:
            _wait_for_start(sock, replies)
        except KeyboardInterrupt:  # while waiting in line: the server drops the command when it gets to it
            with contextlib.suppress(OSError):
                _send(sock, {"interrupt": True})
            print("interrupted", file=sys.stderr)
            return 130
        while True:
            try:
                message = next(replies, None)
                if message is None:
                    print("fsurf serve stopped before the command finished; run it again", file=sys.stderr)
                    return 1
                if "exit" in message:
                    return message["exit"]
                if "started" in message:
                    continue
                stream = sys.stdout if message.get("stream") == "out" else sys.stderr
                stream.write(message["text"])
                stream.flush()
            except KeyboardInterrupt:
                interrupts += 1
                if interrupts > 1:
                    print("interrupted (fsurf serve may still finish the command)", file=sys.stderr)
                    return 130
                with contextlib.suppress(OSError):
                    _send(sock, {"interrupt": True})  # its "interrupted" and status 130 come back
            except BrokenPipeError:  # our reader left (`| head -1`): stop the command, and stay quiet as main does
                with contextlib.suppress(OSError):
                    _send(sock, {"interrupt": True})
                from fsurf.ui.terminal import quiet_stdout

                quiet_stdout()
                return 2
            except (OSError, ValueError) as err:
                print(f"fsurf serve stopped before the command finished ({err}); run it again", file=sys.stderr)
                return 1


def _wait_for_start(sock: socket.socket, replies: _Lines) -> None:
    """Say so when the server is busy with another client's command (it runs one at a time), then wait."""
    sock.settimeout(BUSY_SECONDS)
    try:
        if b"\n" not in replies.buffer:
            chunk = sock.recv(65536)
            replies.buffer += chunk
            if not chunk:
                return  # closed: the main loop says so
    except TimeoutError:
        print(
            "fsurf serve is busy with another command; waiting for it (FSURF_SERVER=0 runs this one on its own)",
            file=sys.stderr,
            flush=True,
        )
    finally:
        sock.settimeout(None)


def _isatty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


# --- the server ------------------------------------------------------------------------------------------


class _Stop(BaseException):
    """Ctrl-C or SIGTERM sent to the server itself: stop the command running, if any, and then the server."""


class _Relay(io.TextIOBase):
    """A text stream that sends what is written to the client; says it is a terminal if the client's is.

    A write after the client has gone is dropped (and stops the command), so the command never
    meets a BrokenPipeError that belongs to the client.
    """

    def __init__(self, request: _Request, name: str, tty: bool):
        self.request, self.name, self.tty = request, name, tty

    def writable(self) -> bool:
        return True

    def isatty(self) -> bool:
        return self.tty

    def write(self, text: str) -> int:
        if text:
            self.request.send({"stream": self.name, "text": text})
        return len(text)


class _Request:
    """One client's command: its connection, and whether the client asked to stop it (or went away)."""

    def __init__(self, conn: socket.socket):
        self.conn = conn
        self.lock = threading.Lock()
        self.running = True
        self.stopped = False
        self.interrupt_pending = False  # an interrupt_main() of ours that the SIGINT handler has not taken yet

    def send(self, message: dict) -> None:
        with self.lock:
            if self.conn is None:
                return
            try:
                _send(self.conn, message)
            except OSError:
                self.conn = None
        if self.conn is None:
            self.stop()

    def stop(self) -> None:
        """Interrupt the command, as Ctrl-C interrupts a render in its own process."""
        import _thread

        with self.lock:
            if not self.running or self.stopped:
                return
            self.stopped = self.interrupt_pending = True
        _thread.interrupt_main()  # runs the server's SIGINT handler in the main thread, which sees it is ours

    def watch(self, rest) -> None:
        """The client's later messages: an interrupt, or the end of the connection."""
        try:
            for message in rest:
                if message.get("interrupt"):
                    self.stop()
        except (OSError, ValueError):
            pass
        self.stop()  # the client went away: nobody waits for the result


@contextlib.contextmanager
def _as_the_client(message: dict, request: _Request):
    """The client's folder, environment and streams for the command's duration; the server's own after."""
    saved_env, saved_cwd = dict(os.environ), os.getcwd()
    tty_out, tty_err = message.get("tty", [False, False])
    try:
        os.chdir(message["cwd"])
        os.environ.clear()
        os.environ.update(message["env"])
        with contextlib.redirect_stdout(_Relay(request, "out", tty_out)):
            with contextlib.redirect_stderr(_Relay(request, "err", tty_err)):
                yield
    finally:
        os.environ.clear()
        os.environ.update(saved_env)
        os.chdir(saved_cwd)


def _run_command(command, message: dict, request: _Request) -> int:
    """`fsurf ARGV` as `command` (fsurf.ui.cli.main) runs it, in the client's folder and environment; its status."""
    try:
        with _as_the_client(message, request):
            try:
                return command(list(message["argv"]))  # an explicit argv: main never sends it to a server
            except SystemExit as exit:  # argparse's errors and --version
                code = exit.code
                return code if isinstance(code, int) else (0 if code is None else 1)
            except KeyboardInterrupt:  # one that came outside main's own handler
                print("interrupted", file=sys.stderr)
                return 130
            except Exception:  # a bug: the client sees the traceback, and the server goes on
                import traceback

                traceback.print_exc()
                return 1
    except (OSError, KeyError) as err:  # the client's folder is gone, or the request is malformed
        request.send({"stream": "err", "text": f"fsurf serve cannot run this command: {err}\n"})
        return 2


class _Server:
    """The listening socket, the command running now, and the signal policy between them."""

    def __init__(self, command, idle_minutes: float, log):
        self.command, self.idle_minutes, self.log = command, idle_minutes, log
        self.request: _Request | None = None

    def on_sigint(self, signum, frame) -> None:
        request = self.request
        if request is not None and request.interrupt_pending:  # the client's Ctrl-C, relayed by request.stop()
            request.interrupt_pending = False
            if request.running:
                raise KeyboardInterrupt
            return  # it came as the command ended: nothing left to stop
        raise _Stop  # Ctrl-C at the server's own terminal

    def on_sigterm(self, signum, frame) -> None:
        raise _Stop

    def run(self, listener: socket.socket) -> None:
        while True:
            try:
                conn, _ = listener.accept()
            except TimeoutError:
                self.log(f"no client for {self.idle_minutes:g} min: stopping")
                return
            with conn:
                conn.settimeout(None)
                if _same_user(conn):
                    self.handle(conn)

    def handle(self, conn: socket.socket) -> None:
        replies = _Lines(conn)
        try:
            message = next(replies)
        except (StopIteration, OSError, ValueError):
            return
        request = _Request(conn)
        request.send({"started": True})  # the client stops waiting in line
        self.request = request
        start = time.perf_counter()
        threading.Thread(target=request.watch, args=(replies,), name="fsurf-serve-client", daemon=True).start()
        status = 130
        try:
            status = _run_command(self.command, message, request)
        except _Stop:
            request.send({"stream": "err", "text": "interrupted: fsurf serve was stopped\n"})
            raise
        finally:  # _Stop too: the client hears that its command stopped, before the server goes
            with request.lock:
                request.running = False
            request.send({"exit": status})
            argv = message.get("argv") or ["?"]
            self.log(f"{argv[0]} in {message.get('cwd')} → {status} in {time.perf_counter() - start:.2f} s")


def _warm(log) -> None:
    """Load what the first commands need: the renderer with the default marcher, and for a new equation
    sympy, the parser and numba's compiler (its first compile in a process costs seconds more than later)."""
    start = time.perf_counter()
    import fsurf
    import fsurf.kernels.pruned  # noqa: F401 (code generation, for a new equation)
    import fsurf.kernels.surface  # noqa: F401
    from fsurf.lang.parse import parse

    fsurf.render("sin(x) sin(y) sin(z) = -0.1", width=16, height=16, bounds=(-5, 5))
    parse("s := sin(2 x); s cos(y) + z^2 = 1")
    _first_compile()
    log(f"warm in {time.perf_counter() - start:.1f} s")


def _first_compile() -> None:
    import numba

    @numba.njit(cache=False)
    def warm(values):
        total = 0.0
        for v in values:
            total += v
        return total

    import numpy as np

    warm(np.zeros(2))


def _same_user(conn: socket.socket) -> bool:
    """The socket's folder is private already; this checks the peer too, where the system says who it is."""
    if not hasattr(socket, "SO_PEERCRED"):
        return True
    import struct

    credentials = conn.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
    _, uid, _ = struct.unpack("3i", credentials)
    return uid == os.getuid()


def serve(command, idle_minutes: float = IDLE_MINUTES) -> int:
    """Run `command(argv)` (fsurf.ui.cli.main, which imports this module) for this code's clients until Ctrl-C,
    SIGTERM or `idle_minutes` without one; returns the exit status."""
    import signal

    from fsurf.errors import FsurfError

    def log(line: str) -> None:
        print(f"fsurf serve: {line}", file=sys.stderr, flush=True)

    if not hasattr(socket, "AF_UNIX"):
        raise FsurfError("fsurf serve needs Unix sockets, which this system lacks")
    if idle_minutes <= 0:
        raise FsurfError(f"--idle must be more than 0 minutes, got {idle_minutes:g}")
    try:
        _private_folder()
    except OSError as err:
        raise FsurfError(f"cannot make the server's socket folder: {err}") from None
    path = socket_path()
    probe = connect(path)
    if probe is not None:
        probe.close()
        log(f"a server for this fsurf and these settings runs already ({path})")
        return 0
    with contextlib.suppress(FileNotFoundError):
        path.unlink()  # a dead server's socket
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    listener.bind(str(path))
    listener.listen(16)
    listener.settimeout(idle_minutes * 60)
    server = _Server(command, idle_minutes, log)
    handlers = signal.signal(signal.SIGINT, server.on_sigint), signal.signal(signal.SIGTERM, server.on_sigterm)
    try:
        try:
            _warm(log)
        except Exception as err:  # a bug, or a broken cache: commands still run, each loading what it needs
            log(f"warming up failed ({type(err).__name__}: {err}); serving without it")
        log(f"ready on {path}: fsurf {', '.join(COMMANDS)} now run in this process; Ctrl-C stops it")
        server.run(listener)
    except (_Stop, KeyboardInterrupt):
        log("stopped")
    finally:
        signal.signal(signal.SIGINT, handlers[0])
        signal.signal(signal.SIGTERM, handlers[1])
        listener.close()
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
    return 0
