"""Run the ``depthbins-*`` console scripts without paying the interpreter's import each time.

A console script's start on the 2-core machine is ~14 s of importing torch, torchvision, Lightning,
torchmetrics (SciPy) and Hydra — over half of a tiny test training. Each pytest worker starts one
server (:mod:`tests.app._warm_server`) that imports them once and forks a child per command: a real
process with its own pid, environment, working directory and standard streams, which the tests
signal, wait for and read like a ``subprocess.Popen``. :func:`run` and :func:`popen` take the
commands ``subprocess`` would; anything that is not a depthbins console script under this
environment's ``bin/`` (or everything, with ``DEPTHBINS_TEST_COLD=1``) runs as a plain subprocess.
"""

from __future__ import annotations

import atexit
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from multiprocessing.connection import Connection
from pathlib import Path

BIN = Path(sys.executable).parent
SERVER = Path(__file__).with_name("_warm_server.py")


def _scripts() -> set[str]:
    from importlib.metadata import entry_points

    return {ep.name for ep in entry_points(group="console_scripts") if ep.value.startswith("depthbins.")}


class _Server:
    def __init__(self, env: dict):
        ours, theirs = socket.socketpair()
        self.proc = subprocess.Popen([sys.executable, str(SERVER), str(theirs.fileno())], pass_fds=[theirs.fileno()], env=env,
                                     stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        theirs.close()
        self.conn = Connection(ours.detach())
        self.lock = threading.Lock()
        if not self.conn.poll(300):
            raise RuntimeError("the warm launcher did not start within 300 s")
        self.conn.recv()

    def ask(self, *msg):
        with self.lock:
            self.conn.send(msg)
            return self.conn.recv()

    def close(self) -> None:
        try:
            self.conn.close()
            self.proc.wait(timeout=10)
        except Exception:
            self.proc.kill()


_server: _Server | None = None
_unavailable = False


def _get_server(env: dict) -> _Server | None:
    global _server, _unavailable
    if _unavailable or os.environ.get("DEPTHBINS_TEST_COLD") == "1":
        return None
    if _server is not None and _server.proc.poll() is None:
        return _server
    try:
        _server = _Server(env)
        atexit.register(_server.close)
    except Exception as err:  # fall back to plain subprocesses
        print(f"warm launcher unavailable ({err}); running plain subprocesses", file=sys.stderr)
        _unavailable = True
        _server = None
    return _server


class WarmProcess:
    """The part of ``subprocess.Popen``'s interface the tests use, for a forked child."""

    def __init__(self, server: _Server, args: list[str], env: dict, cwd: str | None):
        self.args = args
        self._server = server
        self._dir = tempfile.mkdtemp(prefix="warm-")
        self._out, self._err = os.path.join(self._dir, "out"), os.path.join(self._dir, "err")
        self.pid = server.ask("spawn", list(args), dict(env), str(cwd or os.getcwd()), self._out, self._err)
        self.returncode: int | None = None
        self.stdout = self.stderr = None

    def poll(self) -> int | None:
        if self.returncode is None:
            self.returncode = self._server.ask("poll", self.pid)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if deadline is not None and time.monotonic() > deadline:
                raise subprocess.TimeoutExpired(self.args, timeout)
            time.sleep(0.05)
        return self.returncode

    def communicate(self, timeout: float | None = None) -> tuple[str, str]:
        self.wait(timeout)
        return Path(self._out).read_text(errors="replace"), Path(self._err).read_text(errors="replace")

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            os.kill(self.pid, sig)

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


def _warm(args, env: dict | None) -> _Server | None:
    first = Path(str(args[0]))
    if first.parent != BIN or first.name not in _scripts():
        return None
    return _get_server(env or dict(os.environ))


def popen(args, env: dict | None = None, cwd=None):
    """``subprocess.Popen(args, stdout=PIPE, stderr=PIPE, text=True, env=env, cwd=cwd)``, warm where it can."""
    args = [str(a) for a in args]
    server = _warm(args, env)
    if server is None:
        return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=cwd)
    return WarmProcess(server, args, env or dict(os.environ), cwd)


def run(args, env: dict | None = None, cwd=None, timeout: float | None = None) -> subprocess.CompletedProcess:
    """``subprocess.run(args, capture_output=True, text=True, env=env, cwd=cwd, timeout=timeout)``, warm where it can."""
    args = [str(a) for a in args]
    if _warm(args, env) is None:
        return subprocess.run(args, capture_output=True, text=True, env=env, cwd=cwd, timeout=timeout)
    proc = popen(args, env, cwd)
    try:
        out, err = proc.communicate(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(30)
        raise
    return subprocess.CompletedProcess(args, proc.returncode, out, err)
