"""What a job leaves behind: ``status.json``, ``metrics.json`` / ``metrics.csv`` and the printed table.

Every file is written atomically (:func:`~depthbins.files.atomic_write_text`): a reader — the
report, a dashboard, a person — sees the old or the new contents, never a truncated file, even when
the disk fills up or the job is killed mid-write.

``status.json`` records ``status`` (``running`` → ``completed`` | ``failed`` | ``interrupted``), the
error, the process (``pid``, ``host``) and a ``heartbeat`` time refreshed every
:data:`HEARTBEAT_SECONDS` while the job lives, so that :mod:`depthbins.report` can tell a job that is
still running from one that was killed (SIGKILL leaves ``running`` behind).
"""

from __future__ import annotations

import csv
import io
import json
import os
import socket
import threading
import time
from pathlib import Path

from depthbins.files import atomic_write_text
from depthbins.metrics.depth_errors import METRIC_NAMES

STATUS_FILE = "status.json"
METRICS_FILE = "metrics.json"
METRICS_CSV = "metrics.csv"
HEARTBEAT_SECONDS = 30.0

#: The table's column headers, in the paper's order.
METRIC_HEADERS = {"abs_rel": "AbsRel", "sq_rel": "SqRel", "rmse": "RMSE", "rmse_log": "RMSElog", "a1": "d<1.25", "a2": "d<1.25^2", "a3": "d<1.25^3"}


class Status:
    """``status.json`` of a run: ``update(**fields)`` rewrites it atomically; a daemon thread
    refreshes ``heartbeat`` (and ``global_step`` when :attr:`step_source` is set) meanwhile."""

    def __init__(self, run_dir: Path, **fields):
        self.path = Path(run_dir) / STATUS_FILE
        self.data: dict = {"status": "running", "started": time.time(), "pid": os.getpid(), "host": socket.gethostname(), **fields}
        self.step_source = None  # callable -> int
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def __getitem__(self, key):
        return self.data[key]

    def __setitem__(self, key, value) -> None:
        self.data[key] = value

    def get(self, key, default=None):
        return self.data.get(key, default)

    def update(self, **fields) -> None:
        with self._lock:
            self.data.update(fields)
            self.data["heartbeat"] = time.time()
            if self.step_source is not None:
                try:
                    self.data["global_step"] = int(self.step_source())
                except Exception:  # the trainer may be gone
                    pass
            try:
                atomic_write_text(self.path, json.dumps(self.data, indent=2, default=str))
            except OSError:
                if fields.get("status", "running") != "running":
                    raise  # the final status must not be lost silently; heartbeats may be

    def start_heartbeat(self, seconds: float = HEARTBEAT_SECONDS) -> None:
        def beat():
            while not self._stop.wait(seconds):
                self.update()

        self.update()
        self._thread = threading.Thread(target=beat, name="depthbins-heartbeat", daemon=True)
        self._thread.start()

    def stop_heartbeat(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)


def read_json(path: Path) -> tuple[dict | None, str | None]:
    """``(data, None)`` or ``(None, why it cannot be read)`` — never raises."""
    try:
        return json.loads(Path(path).read_text()), None
    except FileNotFoundError:
        return None, "missing"
    except (OSError, ValueError) as err:
        return None, f"unreadable {Path(path).name} ({type(err).__name__}: {err})"


def write_metrics(run_dir: Path, metrics: dict[str, float], extra: dict, merge: bool = False) -> dict[str, float]:
    """``metrics.json`` (``extra`` + ``metrics``) and a one-row ``metrics.csv``, both atomic.

    ``merge``: keep the metrics already in the file and update them with ``metrics`` (a resumed run
    adds its results to the earlier ones; a resume that computes nothing keeps them). Returns what
    was written.
    """
    run_dir = Path(run_dir)
    if merge:
        old, _ = read_json(run_dir / METRICS_FILE)
        if old and isinstance(old.get("metrics"), dict):
            metrics = {**old["metrics"], **metrics}
            extra = {**{k: v for k, v in old.items() if k != "metrics"}, **extra}
    atomic_write_text(run_dir / METRICS_FILE, json.dumps({**extra, "metrics": metrics}, indent=2))
    buf = io.StringIO()
    writer = csv.writer(buf)
    writer.writerow(list(metrics))
    writer.writerow([f"{v:.6f}" for v in metrics.values()])
    atomic_write_text(run_dir / METRICS_CSV, buf.getvalue())
    return metrics


PER_IMAGE_CSV = "per_image.csv"


def write_per_image(run_dir: Path, per_image) -> Path | None:
    """``per_image.csv``: one row per test image (its index in ``test_files.txt`` and the seven
    errors), for paired comparisons between runs (:mod:`depthbins.report`)."""
    if per_image is None:
        return None
    index, errors = per_image
    buf = io.StringIO()
    writer = csv.writer(buf)
    writer.writerow(["index", *METRIC_NAMES])
    for i, row in zip(index.tolist(), errors.tolist()):
        writer.writerow([i, *(f"{v:.8g}" for v in row)])
    path = Path(run_dir) / PER_IMAGE_CSV
    atomic_write_text(path, buf.getvalue())
    return path


def read_per_image(run_dir: Path) -> dict[int, list[float]] | None:
    """``{index: [7 errors]}`` from a run's ``per_image.csv`` (``None`` if it has none)."""
    path = Path(run_dir) / PER_IMAGE_CSV
    try:
        rows = list(csv.reader(io.StringIO(path.read_text())))
    except (OSError, UnicodeDecodeError):
        return None
    if not rows or rows[0][:1] != ["index"]:
        return None
    return {int(r[0]): [float(v) for v in r[1:]] for r in rows[1:] if r}


def format_table(metrics: dict[str, float], prefix: str = "test/") -> str:
    """The seven Eigen metrics as a two-line table, with the median ratio, the constant-depth
    baseline and the image count under it."""
    heads = [METRIC_HEADERS[n] for n in METRIC_NAMES]
    row = [f"{metrics.get(prefix + n, float('nan')):.3f}" for n in METRIC_NAMES]
    widths = [max(len(h), len(r)) for h, r in zip(heads, row)]
    lines = [" | ".join(h.rjust(w) for h, w in zip(heads, widths)), " | ".join(r.rjust(w) for r, w in zip(row, widths))]
    extra = []
    if prefix + "ratio_mean" in metrics:
        extra.append(f"median ratio {metrics[prefix + 'ratio_mean']:.3f} ± {metrics[prefix + 'ratio_std']:.3f}")
    if prefix + "const_abs_rel" in metrics:
        extra.append(f"constant-depth AbsRel {metrics[prefix + 'const_abs_rel']:.3f}")
    if prefix + "count" in metrics:
        extra.append(f"{int(metrics[prefix + 'count'])} images")
    return "\n".join(lines + (["(" + "; ".join(extra) + ")"] if extra else []))
