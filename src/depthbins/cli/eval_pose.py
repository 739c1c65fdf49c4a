"""``depthbins-eval-pose``: Monodepth2's pose evaluation of a checkpoint on a KITTI odometry sequence.
::

    depthbins-eval-pose ckpt_path=…/last.ckpt data.root=/data/kitti_odom data.split_dir=/data/splits/odom sequence=9

Prints the 5-frame-snippet ATE (mean, std) and writes ``<ckpt stem>.pose_<nn>/metrics.json``,
``metrics.csv`` and ``poses.npy`` next to the checkpoint (an existing result is kept).
"""

from __future__ import annotations

import sys

from omegaconf import DictConfig

from depthbins.cli._hydra import hydra_app


@hydra_app("eval_pose")
def main(cfg: DictConfig) -> None:
    from depthbins.config import ConfigError
    from depthbins.data.errors import DataError
    from depthbins.app.evaluate_pose import evaluate_pose

    try:
        evaluate_pose(cfg)
    except (ConfigError, DataError) as err:
        sys.exit(f"depthbins-eval-pose: {err}")


if __name__ == "__main__":
    main()
