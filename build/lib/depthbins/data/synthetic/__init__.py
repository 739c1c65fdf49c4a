"""Synthetic street scenes written in KITTI raw's exact on-disk format (``depthbins-synth``)."""

from depthbins.data.synthetic.generator import SynthConfig, SyntheticDrive, generate_dataset

__all__ = ["SynthConfig", "SyntheticDrive", "generate_dataset"]
