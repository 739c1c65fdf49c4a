"""Loading the released Monodepth2 weight files into the continuous-head model.

The files are ``encoder.pth`` (ResNet encoder; also stores ``height``, ``width``, ``use_stereo``),
``depth.pth`` (decoder), ``pose_encoder.pth`` (6-channel encoder) and ``pose.pth`` (pose decoder,
two predicted frames). depthbins' parameter names are Monodepth2's, so the state dicts load as they
are; anything that does not match is reported with its file, key and shapes.
"""

from __future__ import annotations

from pathlib import Path

import torch.nn as nn

from depthbins.errors import DataError
from depthbins.files import load_torch_file

FILES = {"encoder.pth": ("depth_net", "encoder"), "depth.pth": ("depth_net", "decoder"), "pose_encoder.pth": ("pose_net", "encoder"), "pose.pth": ("pose_net", "decoder")}
NON_TENSOR_KEYS = ("height", "width", "use_stereo")


class WeightsMismatch(DataError):
    """A weight file does not fit the model."""


def load_state(module: nn.Module, state: dict, source: str) -> None:
    """``load_state_dict`` with a report of every missing, unexpected or mis-shaped key."""
    state = {k: v for k, v in state.items() if k not in NON_TENSOR_KEYS}
    own = module.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    shapes = [f"{k}: file {tuple(state[k].shape)} vs model {tuple(own[k].shape)}" for k in sorted(set(own) & set(state)) if tuple(state[k].shape) != tuple(own[k].shape)]
    if missing or unexpected or shapes:
        lines = [f"{source} does not fit {type(module).__name__}:"]
        lines += [f"  missing {k}" for k in missing[:10]] + [f"  unexpected {k}" for k in unexpected[:10]] + [f"  {s}" for s in shapes[:10]]
        raise WeightsMismatch("\n".join(lines) + "\n(Monodepth2 weights fit the continuous head with a ResNet of the same depth; the released pose.pth predicts 2 frames.)")
    module.load_state_dict(state)


def load_monodepth2(model: nn.Module, folder: str | Path, pose: bool = True) -> dict:
    """Load a Monodepth2 weights folder into ``model`` (a ``DepthPoseModel`` or anything with
    ``depth_net`` / ``pose_net``). Returns the extra values of ``encoder.pth`` (height, width, use_stereo)."""
    folder = Path(folder)
    extra = {}
    for name, (net, part) in FILES.items():
        if not pose and net == "pose_net":
            continue
        path = folder / name
        if not path.is_file():
            raise WeightsMismatch(f"{path} is missing (a Monodepth2 weights folder holds {', '.join(FILES)})")
        state = load_torch_file(path, "Monodepth2 weight file")
        if name == "encoder.pth":
            extra = {k: state[k] for k in NON_TENSOR_KEYS if k in state}
        load_state(getattr(getattr(model, net), part), state, str(path))
    return extra
