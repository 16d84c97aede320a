"""`fsurf serve`: a command sent to a warm server gives what it gives in a process of its own, and faster.

Each test talks to a real server in a child process, through the `fsurf` command as a user
types it. The server is keyed by a variable of this module's own, so no other server
(a developer's, another test process's) answers.
"""

import os
import re
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest
from helpers.waiting import wait_for

pytestmark = pytest.mark.skipif(not hasattr(__import__("socket"), "AF_UNIX"), reason="fsurf serve needs Unix sockets")

EQUATION = "sin(x) sin(y) sin(z) = -0.1"


def environment(**extra) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "FSURF_SERVER"}
    return {**env, **extra}


class Server:
    """A `fsurf serve` child with its log in a file (a pipe nobody reads would fill and stop it)."""

    def __init__(self, folder: Path, env: dict):
        self.env, self.log = env, folder / "serve.log"
        with open(self.log, "w") as log:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "fsurf", "serve", "--idle", "20"], stdout=log, stderr=log, env=env
            )
        if not wait_for(lambda: "ready on" in self.text() or self.proc.poll() is not None, timeout=300):
            self.stop()
            pytest.fail(f"fsurf serve was not ready in 300 s:\n{self.text()}")
        assert self.proc.poll() is None, self.text()
        self.socket = Path(re.search(r"ready on (\S+):", self.text()).group(1))

    def text(self) -> str:
        return self.log.read_text()

    def served(self) -> int:
        """How many commands it has run."""
        return len(re.findall(r"^fsurf serve: \w+ in .* → -?\d+ in", self.text(), re.MULTILINE))

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    env = environment(FSURF_TEST_SERVER=uuid.uuid4().hex)
    started = Server(tmp_path_factory.mktemp("serve"), env)
    yield started
    started.stop()


def fsurf(*args, env, cwd, timeout=300):
    return subprocess.run(
        [sys.executable, "-m", "fsurf", *args], capture_output=True, text=True, env=env, cwd=cwd, timeout=timeout
    )


def test_a_served_render_writes_in_the_clients_folder_the_image_its_own_process_writes(server, tmp_path):
    before = server.served()
    args = ("render", EQUATION, "--size", "48x32", "--stats")
    served = fsurf(*args, "-o", "served.png", env=server.env, cwd=tmp_path)
    assert served.returncode == 0, served.stderr
    assert server.served() == before + 1, server.text()
    alone = fsurf(*args, "-o", "alone.png", env={**server.env, "FSURF_SERVER": "0"}, cwd=tmp_path)
    assert alone.returncode == 0, alone.stderr
    assert server.served() == before + 1  # FSURF_SERVER=0: not sent
    assert (tmp_path / "served.png").read_bytes() == (tmp_path / "alone.png").read_bytes()
    assert served.stdout.splitlines()[0] == "wrote served.png"
    assert "rays 1536, hits" in served.stdout  # --stats printed by the server reaches the client's stdout


def test_a_served_command_imports_neither_numba_nor_sympy_in_the_client(server, tmp_path):
    code = (
        "import sys; sys.argv = ['fsurf', 'render', sys.argv[1], '--size', '16x16', '-o', 'f.png'];"
        "from fsurf.ui.cli import main; status = main();"
        "print(status, sorted(m for m in ('numba', 'numpy', 'sympy', 'lark') if m in sys.modules))"
    )
    r = subprocess.run(
        [sys.executable, "-c", code, EQUATION], capture_output=True, text=True, env=server.env, cwd=tmp_path
    )
    assert r.stdout.splitlines()[-1] == "0 []", r.stdout + r.stderr
    assert (tmp_path / "f.png").exists()


def test_a_user_error_through_the_server_is_the_same_message_status_and_no_file(server, tmp_path):
    before = server.served()
    served = fsurf("render", "x^2 + y^2 +", "-o", "f.png", env=server.env, cwd=tmp_path)
    alone = fsurf("render", "x^2 + y^2 +", "-o", "f.png", env={**server.env, "FSURF_SERVER": "0"}, cwd=tmp_path)
    assert server.served() == before + 1
    assert (served.returncode, served.stdout, served.stderr) == (alone.returncode, alone.stdout, alone.stderr)
    assert served.returncode == 2 and "^" in served.stderr and "Traceback" not in served.stderr
    bad_option = fsurf("render", EQUATION, "--size", "big", "-o", "f.png", env=server.env, cwd=tmp_path)
    assert bad_option.returncode == 2 and "size" in bad_option.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_script_runs_in_the_clients_folder(server, tmp_path):
    # the script, its relative output and its definitions are the client's, not the server's folder's
    (tmp_path / "scene.fsurf").write_text(
        'r := 0.8\nx^2 + y^2 + z^2 = r^2\nbounds -1:1\nsize 40x40\nsave "out/ball.png"\n'
    )
    (tmp_path / "out").mkdir()
    r = fsurf("run", "scene.fsurf", env=server.env, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "out" / "ball.png").exists()
    assert not (Path.cwd() / "out" / "ball.png").exists()


def test_ctrl_c_stops_the_served_render_and_no_file_appears(server, tmp_path):
    render = ("render", EQUATION, "--size", "1600x1600", "--aa", "3", "--set", "adaptive_aa=0", "-o", "big.png")
    before = server.served()
    proc = subprocess.Popen(
        [sys.executable, "-m", "fsurf", *render],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=server.env,
        cwd=tmp_path,
    )
    try:
        time.sleep(2.0)  # the client has sent it: the server marches now (its rays take many seconds)
        assert proc.poll() is None, "the render ended before it was interrupted"
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=240)
    finally:
        proc.kill()
    assert proc.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    assert "busy" not in stderr  # the server took it at once (and said so) though it ran for seconds
    assert wait_for(lambda: server.served() == before + 1, timeout=60)
    time.sleep(0.5)
    assert list(tmp_path.iterdir()) == []  # no image, and no hidden half-written one
    assert server.proc.poll() is None  # the server goes on
    after = fsurf("render", EQUATION, "--size", "16x16", "-o", "small.png", env=server.env, cwd=tmp_path)
    assert after.returncode == 0 and server.served() == before + 2


def test_other_settings_or_a_dead_server_mean_a_process_of_its_own(server, tmp_path):
    before = server.served()
    other = fsurf(
        "render", EQUATION, "--size", "16x16", "-o", "a.png", env={**server.env, "NUMBA_NUM_THREADS": "1"}, cwd=tmp_path
    )
    assert other.returncode == 0 and (tmp_path / "a.png").exists()
    assert server.served() == before  # other thread settings: another key, so this server was not asked
    env = environment(FSURF_TEST_SERVER=uuid.uuid4().hex)
    dead = Server(tmp_path, env)
    dead.proc.kill()  # SIGKILL: its socket file stays behind
    dead.proc.wait()
    assert dead.socket.exists()
    r = fsurf("render", EQUATION, "--size", "16x16", "-o", "b.png", env=env, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "b.png").exists()
    dead.socket.unlink()


def test_a_second_server_for_the_same_settings_says_so_and_leaves(server, tmp_path):
    r = fsurf("serve", env=server.env, cwd=tmp_path, timeout=120)
    assert r.returncode == 0
    assert "runs already" in r.stderr
    assert server.proc.poll() is None


def test_stopping_the_server_stops_its_command_and_tells_the_client(tmp_path):
    own = Server(tmp_path, environment(FSURF_TEST_SERVER=uuid.uuid4().hex))
    work = tmp_path / "work"
    work.mkdir()
    render = ("render", EQUATION, "--size", "1600x1600", "--aa", "3", "--set", "adaptive_aa=0", "-o", "big.png")
    proc = subprocess.Popen(
        [sys.executable, "-m", "fsurf", *render], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env=own.env, cwd=work,
    )  # fmt: skip
    try:
        time.sleep(2.0)
        assert proc.poll() is None, "the render ended before the server was stopped"
        own.proc.send_signal(signal.SIGTERM)
        _, stderr = proc.communicate(timeout=240)
        assert own.proc.wait(timeout=60) == 0
    finally:
        proc.kill()
        own.stop()
    assert proc.returncode == 130 and "fsurf serve was stopped" in stderr, stderr
    assert list(work.iterdir()) == []
    assert not own.socket.exists()  # it removed its socket


def test_a_command_that_waits_for_another_says_so_and_then_runs(server, tmp_path):
    # the server runs one command at a time: the second client says it waits, and gets its image after
    first = subprocess.Popen(
        [sys.executable, "-m", "fsurf", "render", EQUATION, "--size", "900x900", "--aa", "3", "-o", "first.png"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=server.env, cwd=tmp_path,
    )  # fmt: skip
    try:
        time.sleep(1.0)
        assert first.poll() is None, "the first render ended before the second was sent"
        second = fsurf("render", EQUATION, "--size", "16x16", "-o", "second.png", env=server.env, cwd=tmp_path)
        first.communicate(timeout=240)
    finally:
        first.kill()
    assert first.returncode == 0 and second.returncode == 0, second.stderr
    assert "fsurf serve is busy with another command; waiting" in second.stderr
    assert (tmp_path / "first.png").exists() and (tmp_path / "second.png").exists()
