"""What a job leaves behind: ``status.json``, ``metrics.json`` / ``metrics.csv`` and the printed table.

Every file is written atomically (:func:`~depthbins.files.atomic_write_text`): a reader — the
report, a dashboard, a person — sees the old or the new contents, never a truncated file, even when
the disk fills up or the job is killed mid-write.

``status.json`` records ``status`` (``running`` → ``completed`` | ``failed`` | ``interrupted``), the
error, the process (``pid``, ``host``) and a ``heartbeat`` time refreshed every
``HEARTBEAT_SECONDS`` while the job lives, so that :mod:`depthbins.app.report` can tell a job that is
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
from depthbins.metrics.depth_errors import METRIC_LABELS, METRIC_NAMES, SPARSIFICATION_LABELS

STATUS_FILE = "status.json"
METRICS_FILE = "metrics.json"
METRICS_CSV = "metrics.csv"
HEARTBEAT_SECONDS = 30.0


class Status:
    """``status.json`` of a run: ``update(**fields)`` rewrites it atomically; a daemon thread
    refreshes ``heartbeat`` (and ``global_step`` when ``step_source`` is set) meanwhile."""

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


def output_dir(ckpt: Path, kind: str) -> Path:
    """Where a job writes what it made of a checkpoint (``kind``: ``eval``, ``pose_09``, …):
    ``<checkpoint folder>/<checkpoint stem>.<kind>/``, or, when that folder already holds results
    (``metrics.json``), a new ``<stem>.<kind>_<YYYYmmdd_HHMMSS>[_<n>]`` beside it — an earlier
    result is never overwritten. The folder is created."""
    ckpt = Path(ckpt)
    out = ckpt.parent / f"{ckpt.stem}.{kind}"
    if (out / METRICS_FILE).exists():
        stamped = ckpt.parent / f"{ckpt.stem}.{kind}_{time.strftime('%Y%m%d_%H%M%S')}"
        out, n = stamped, 1
        while out.exists():
            out, n = stamped.with_name(f"{stamped.name}_{n}"), n + 1
    out.mkdir(parents=True, exist_ok=True)
    return out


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


def uncertainty_keys(sources) -> list[str]:
    """``ause_<metric>/<source>``, ``aurg_<metric>/<source>`` for every source, in table order."""
    from depthbins.metrics.sparsification import UNCERTAINTY_METRICS

    return [f"{kind}_{m}/{src}" for src in sources for m in UNCERTAINTY_METRICS for kind in ("ause", "aurg")]


def write_per_image(run_dir: Path, per_image, uncertainty=None, sources=()) -> Path | None:
    """``per_image.csv``: one row per test image (its index in ``test_files.txt`` and the seven
    errors, then each uncertainty source's AUSE/AURG), for paired comparisons between runs
    (:mod:`depthbins.app.report`). ``uncertainty``: the module's ``test_uncertainty``."""
    if per_image is None:
        return None
    index, errors = per_image
    extra: dict[int, list[float]] = {}
    columns = uncertainty_keys(sources) if uncertainty is not None else []
    if columns:
        _, u_index, scores = uncertainty
        extra = {int(i): row.reshape(-1).tolist() for i, row in zip(u_index.tolist(), scores)}  # (S, M, 2) → source, metric, (ause, aurg)
    buf = io.StringIO()
    writer = csv.writer(buf)
    writer.writerow(["index", *METRIC_NAMES, *columns])
    for i, row in zip(index.tolist(), errors.tolist()):
        more = extra.get(int(i), [float("nan")] * len(columns)) if columns else []
        writer.writerow([i, *(f"{v:.8g}" for v in row), *(f"{v:.8g}" for v in more)])
    path = Path(run_dir) / PER_IMAGE_CSV
    atomic_write_text(path, buf.getvalue())
    return path


def read_per_image(run_dir: Path, column: str | None = None) -> dict[int, list[float]] | dict[int, float] | None:
    """``{index: [7 errors, …]}`` from a run's ``per_image.csv`` (``None`` if it has none); with
    ``column`` (``abs_rel``, ``ause_abs_rel/entropy`` …), ``{index: value}`` of that column
    (``None`` if the file has no such column)."""
    path = Path(run_dir) / PER_IMAGE_CSV
    try:
        rows = list(csv.reader(io.StringIO(path.read_text())))
    except (OSError, UnicodeDecodeError):
        return None
    if not rows or rows[0][:1] != ["index"]:
        return None
    if column is not None:
        if column not in rows[0]:
            return None
        k = rows[0].index(column)
        return {int(r[0]): float(r[k]) for r in rows[1:] if r}
    return {int(r[0]): [float(v) for v in r[1:]] for r in rows[1:] if r}


def format_uncertainty_table(metrics: dict[str, float], sources, prefix: str = "test/") -> str:
    """AUSE (lower is better) and AURG (higher is better) of each source for AbsRel, RMSE and
    δ<1.25 (as the outlier share), one row per source."""
    from depthbins.metrics.sparsification import UNCERTAINTY_METRICS

    heads = ["source"] + [f"{kind} {SPARSIFICATION_LABELS[m]}" for m in UNCERTAINTY_METRICS for kind in ("AUSE", "AURG")]
    rows = [[src] + [f"{metrics.get(f'{prefix}{kind}_{m}/{src}', float('nan')):.4f}" for m in UNCERTAINTY_METRICS for kind in ("ause", "aurg")]
            for src in sources]
    widths = [max(len(r[i]) for r in [heads, *rows]) for i in range(len(heads))]
    lines = [" | ".join(c.rjust(w) for c, w in zip(r, widths)) for r in [heads, *rows]]
    table = "\n".join(lines + ["(sparsification of the errors by each uncertainty: AUSE lower is better, AURG higher; Poggi et al. 2020)"])
    calibration = format_calibration_table(metrics, sources, prefix)
    return table + ("\n\n" + calibration if calibration else "")


def format_calibration_table(metrics: dict[str, float], sources, prefix: str = "test/") -> str:
    """Coverage of the central 50 / 80 / 95 % intervals and the mean NLL (nats, per metre) of each
    source that stands for a distribution over depth (:mod:`depthbins.metrics.calibration`); ``""``
    when none does."""
    from depthbins.metrics.calibration import REPORTED, level_name

    calibrated = [s for s in sources if f"{prefix}cover50/{s}" in metrics]
    if not calibrated:
        return ""
    heads = ["source"] + [f"in {level_name(p)}%" for p in REPORTED] + ["NLL"]
    rows = [[s] + [f"{metrics[f'{prefix}cover{level_name(p)}/{s}']:.3f}" for p in REPORTED] + [f"{metrics[f'{prefix}nll/{s}']:.3f}"] for s in calibrated]
    widths = [max(len(r[i]) for r in [heads, *rows]) for i in range(len(heads))]
    lines = [" | ".join(c.rjust(w) for c, w in zip(r, widths)) for r in [heads, *rows]]
    return "\n".join(["Calibration in metres (share of ground-truth pixels inside each central interval; nominal 0.5 / 0.8 / 0.95):", *lines,
                      "(after the evaluation's scaling; NLL: mean −log density per metre of the ground truth, lower is better)"])


def format_table(metrics: dict[str, float], prefix: str = "test/") -> str:
    """The seven Eigen metrics as a two-line table, with the median ratio, the constant-depth
    baseline and the image count under it."""
    heads = [METRIC_LABELS[n] for n in METRIC_NAMES]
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


SPARSIFICATION_PNG = "sparsification.png"


def write_sparsification_plot(out_dir: Path, curves: dict, sources, title: str | None = None) -> Path:
    """``sparsification.png``: the mean curves per source against the oracle and random ranking."""
    import cv2

    from depthbins.files import WriteError, describe_write_failure
    from depthbins.plots import figure_to_array, plot_sparsification

    path = Path(out_dir) / SPARSIFICATION_PNG
    image = figure_to_array(plot_sparsification(curves, sources, title))
    if not cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR)):
        raise WriteError(0, describe_write_failure(path, OSError("cv2.imwrite returned False")))
    return path


def write_predictions(out_dir: Path, predictions) -> list[Path]:
    """Monodepth2's ``disps.npy`` — ``(N, h, w)`` scaled disparity at the network's resolution in
    test-list order, as its ``evaluate_depth.py --save_pred_disps`` writes and ``--ext_disp_to_eval``
    reads — and ``uncertainty_<source>.npy`` of the same shape per source."""
    import numpy as np

    from depthbins.files import WriteError, describe_write_failure

    index, disps, maps = predictions
    paths = [Path(out_dir) / "disps.npy"] + [Path(out_dir) / f"uncertainty_{name}.npy" for name in maps]
    for path, array in zip(paths, [disps, *maps.values()]):
        try:
            with open(path, "wb") as f:
                np.save(f, array.numpy().astype(np.float32))
        except OSError as err:
            raise WriteError(err.errno or 0, describe_write_failure(path, err, array.numel() * 4)) from None
    return paths


def write_reliability_plot(out_dir: Path, metrics: dict, sources, title: str | None = None) -> Path | None:
    """``reliability.png``: coverage against nominal level per calibrated source
    (:func:`~depthbins.plots.plot_reliability`); ``None`` (nothing written) when no source was calibrated."""
    import cv2

    from depthbins.files import WriteError, describe_write_failure
    from depthbins.plots import figure_to_array, plot_reliability

    if not any(f"test/cover50/{s}" in metrics for s in sources):
        return None
    path = Path(out_dir) / "reliability.png"
    image = figure_to_array(plot_reliability(metrics, sources, title=title))
    if not cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR)):
        raise WriteError(0, describe_write_failure(path, OSError("cv2.imwrite returned False")))
    return path
