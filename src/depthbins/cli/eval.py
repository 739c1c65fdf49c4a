"""``depthbins-eval``: evaluate a checkpoint with the Eigen protocol.
::

    depthbins-eval ckpt_path=logs/train/runs/<run>/checkpoints/last.ckpt            # its own data
    depthbins-eval ckpt_path=… data=kitti data.root=/data/kitti_raw data.split_dir=/data/splits/eigen

Prints the table in the paper's column order and writes ``<ckpt stem>.eval/metrics.json`` and
``metrics.csv`` next to the checkpoint (an existing result is kept: a new one gets a time stamp).
"""

from __future__ import annotations

from omegaconf import DictConfig

from depthbins.cli._hydra import hydra_app


@hydra_app("eval")
def main(cfg: DictConfig) -> None:
    import sys

    from depthbins.app.evaluate import evaluate_checkpoint
    from depthbins.config import ConfigError
    from depthbins.data.errors import DataError

    try:
        evaluate_checkpoint(cfg)
    except (ConfigError, DataError) as err:
        sys.exit(f"depthbins-eval: {err}")


if __name__ == "__main__":
    main()
