"""``depthbins-prepare-video``: a video (or a folder of videos) → sequence folders for ``data=folder``.

    depthbins-prepare-video input=drive.mp4 output=/data/mine fps=10 fx=720 fy=720 cx=640 cy=360
    depthbins-prepare-video input=videos/ output=/data/mine hfov=90 width=640
"""

from __future__ import annotations

import sys
import time
import warnings

from omegaconf import DictConfig

from depthbins.cli._hydra import hydra_app


@hydra_app("prepare_video")
def main(cfg: DictConfig) -> None:
    import numpy as np

    from depthbins.data.errors import DataError
    from depthbins.data.folder.video import prepare_videos

    warnings.showwarning = lambda message, *_, **__: print(f"warning: {message}", file=sys.stderr)
    given = [cfg[k] is not None for k in ("fx", "fy", "cx", "cy")]
    if any(given) and not all(given):
        sys.exit("depthbins-prepare-video: give all of fx, fy, cx, cy (in the video's pixels), or hfov=")
    K = np.array([[cfg.fx, 0, cfg.cx], [0, cfg.fy, cfg.cy], [0, 0, 1]], dtype=np.float64) if all(given) else None
    t0 = time.perf_counter()
    try:
        summaries = prepare_videos(cfg.input, cfg.output, fps=float(cfg.fps), K=K, hfov=cfg.hfov, width=cfg.width,
                                   static_threshold=float(cfg.static_threshold), ext=cfg.ext, force=bool(cfg.force),
                                   speed=None if cfg.get("speed") is None else float(cfg.speed), gps=cfg.get("gps"),
                                   gps_offset=float(cfg.get("gps_offset") or 0.0))
    except (DataError, FileExistsError, ValueError, OSError) as err:
        sys.exit(f"depthbins-prepare-video: {err}")
    for s in summaries:
        print(s.line())
    kept = sum(s.kept for s in summaries)
    print(f"wrote {kept} frames in {len(summaries)} sequence(s) under {cfg.output} ({time.perf_counter() - t0:.1f} s); "
          f"train with: depthbins-train data=folder data.root={cfg.output}" + (" supervision=mv (metric, from speed.csv)" if cfg.get("speed") is not None else "")
          + (" supervision=mv (metric, from the GPS track's poses.txt)" if cfg.get("gps") is not None else ""))


if __name__ == "__main__":
    main()
