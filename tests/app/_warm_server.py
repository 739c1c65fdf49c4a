"""The warm launcher's server (run as a script by :mod:`tests.app.warm`, never imported by tests).

It imports the heavy third-party libraries once (torch, torchvision, lightning, torchmetrics, hydra,
kornia, OpenCV: about 14 s of a console script's start on the 2-core machine), then forks one child
per request. A child becomes what a fresh ``depthbins-*`` process would be: its own working
directory, environment, argv and standard streams (redirected at the file-descriptor level), default
signal handlers, freshly seeded global RNGs, and the console script's entry point called as its
wrapper calls it; its exit status is the one a fresh process would have (``-N`` for a signal).
No depthbins module is imported before the fork, so every child starts depthbins from scratch.

Protocol (pickled tuples over the inherited socket): ``("spawn", argv, env, cwd, out, err)`` →
``pid``; ``("poll", pid)`` → the exit status or ``None``; EOF ends the server.
"""

from __future__ import annotations

import os
import signal
import sys
from multiprocessing.connection import Connection

PRELOAD = ("numpy", "torch", "torchvision", "lightning", "lightning.pytorch", "torchmetrics", "hydra", "omegaconf", "kornia", "cv2")


def _child(argv: list[str], env: dict, cwd: str, out: str, err: str) -> None:
    code = 1
    try:
        for s in (signal.SIGTERM, signal.SIGUSR1, signal.SIGUSR2, signal.SIGCHLD):
            signal.signal(s, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        os.chdir(cwd)
        os.environ.clear()
        os.environ.update(env)
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        for fd, path in ((1, out), (2, err)):
            target = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            os.dup2(target, fd)
            os.close(target)
        sys.stdout = open(1, "w", buffering=1, closefd=False)
        sys.stderr = open(2, "w", buffering=1, closefd=False)
        import numpy as np
        import torch

        np.random.seed(int.from_bytes(os.urandom(4), "little"))  # a fresh process's global NumPy state
        if env.get("OMP_NUM_THREADS"):
            torch.set_num_threads(int(env["OMP_NUM_THREADS"]))
        from importlib.metadata import entry_points

        (script,) = entry_points(group="console_scripts", name=os.path.basename(argv[0]))
        sys.argv = list(argv)
        main = script.load()
        try:
            result = main()
            code = 0 if result is None or not isinstance(result, int) else result
        except SystemExit as exit_:
            if exit_.code is None:
                code = 0
            elif isinstance(exit_.code, int):
                code = exit_.code
            else:
                print(exit_.code, file=sys.stderr)
                code = 1
        except KeyboardInterrupt:
            _finish()
            signal.signal(signal.SIGINT, signal.SIG_DFL)
            os.kill(os.getpid(), signal.SIGINT)  # as CPython ends on an uncaught KeyboardInterrupt
        except BaseException:
            import traceback

            traceback.print_exc()
            code = 1
        _finish()
    finally:
        os._exit(code)


def _finish() -> None:
    """What interpreter shutdown does before exiting: wait for non-daemon threads, run atexit."""
    import atexit
    import threading

    try:
        threading._shutdown()
    except Exception:
        pass
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:
            pass


def serve(fd: int) -> None:
    import importlib

    for name in PRELOAD:
        importlib.import_module(name)
    conn = Connection(fd)
    done: dict[int, int] = {}

    def reap() -> None:
        while True:
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                return
            if pid == 0:
                return
            done[pid] = os.waitstatus_to_exitcode(status)

    conn.send(("ready", os.getpid()))
    while True:
        reap()
        try:
            if not conn.poll(0.05):
                continue
            msg = conn.recv()
        except (EOFError, OSError):
            break
        if msg[0] == "spawn":
            sys.stdout.flush()
            sys.stderr.flush()
            pid = os.fork()
            if pid == 0:
                conn.close()
                _child(*msg[1:])
            conn.send(pid)
        elif msg[0] == "poll":
            reap()
            conn.send(done.get(msg[1]))


if __name__ == "__main__":
    serve(int(sys.argv[1]))
