"""``depthbins-train``: the training entry point (a thin Hydra app).

    depthbins-train                                              # the main job (synthetic data)
    depthbins-train data=kitti data.root=/data/kitti_raw data.split_dir=/data/splits/eigen_zhou experiment=t1_addv32
    depthbins-train -m discretization=ud,sid,addv bins=16,32,64,128 temperature=0.5,1.0
    depthbins-train resume=logs/train/runs/2026-12-13_10-00-00   # continue a run
"""

from __future__ import annotations

from omegaconf import DictConfig

from depthbins.cli._hydra import hydra_app


@hydra_app("train")
def main(cfg: DictConfig) -> float | None:
    from depthbins.app.train import train

    return train(cfg)


if __name__ == "__main__":
    main()
