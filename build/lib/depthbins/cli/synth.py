"""``depthbins-synth``: write the synthetic KITTI-format dataset at ``data.root``.

    depthbins-synth                                   # the embedded default (data=synthetic)
    depthbins-synth data.root=/tmp/street data.synth.drives=4 data.synth.image_scale=1.0
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from depthbins.cli._hydra import hydra_app


@hydra_app("data_tool")
def main(cfg: DictConfig) -> None:
    from depthbins.data.synthetic.generator import SynthConfig, generate_dataset

    root = Path(cfg.data.root)
    settings = OmegaConf.to_container(cfg.data.synth or {}, resolve=True)
    if root.exists() and any(root.iterdir()) and not cfg.force:
        sys.exit(f"depthbins-synth: {root} already exists and is not empty; pass force=true to write over it")
    t0 = time.perf_counter()
    split_dir = generate_dataset(SynthConfig(root=str(root), **settings))
    print(f"wrote {root} in {time.perf_counter() - t0:.1f} s; splits and gt_depths.npz in {split_dir}")


if __name__ == "__main__":
    main()
