"""Exporting the depth network with its discretisation head: TorchScript or ONNX (``depthbins-export``).

:class:`ExportableDepthNet` returns plain tensors at scale 0, so neither exporter needs dataclasses:

- ``disp`` ``(B, 1, H, W)``: normalised disparity in [0, 1] (``depthbins.geometry.disp_to_depth``
  with the run's depth range turns it into depth; ``METADATA`` records the range);
- for discrete heads also ``prob`` ``(B, N, H, W)``, ``bins`` ``(B, N)`` (``(B, N, H, W)`` for a per-pixel head) and the volume's
  uncertainty: ``entropy`` ``(B, 1, H, W)`` (nats) and ``std`` ``(B, 1, H, W)`` (the bins' standard
  deviation around the soft-argmax, in normalised disparity) — the ``entropy`` and ``std`` sources
  of :mod:`depthbins.uncertainty.sources`, written with operators every runtime has;
- for a decoder that predicts one (``trained_uncertainty=log|self``), any head, last: ``sigma``
  ``(B, 1, H, W)``, the trained σ — the ``log`` or ``self`` source (``depthbins-export`` records
  which, and its unit, in the ONNX metadata).

ONNX: the ``torch.export``-based exporter (``dynamo=True``) at opset :data:`ONNX_OPSET`, a dynamic
batch axis, and a check with onnxruntime against the eager module when onnxruntime is installed
(``pip install 'depthbins[export]'``).
"""

from __future__ import annotations

import importlib.util
import io
import json
import warnings
from pathlib import Path

import torch
import torch.nn as nn
from torch import Tensor

from depthbins.files import atomic_write_bytes
from depthbins.networks.depth_net import DepthNet

#: ONNX opset — onnxruntime has run it since 1.14 (2023); the exporter's own default
ONNX_OPSET = 18
FORMATS = ("torchscript", "onnx")


class ExportableDepthNet(nn.Module):
    def __init__(self, depth_net: DepthNet, uncertainty: bool = False):
        super().__init__()
        self.depth_net = depth_net
        self.uncertainty = bool(uncertainty)

    def output_names(self) -> list[str]:
        names = ["disp"]
        if self.depth_net.decoder.head(0).is_discrete:
            names += ["prob", "bins"] + (["entropy", "std"] if self.uncertainty else [])
        return names + (["sigma"] if self.depth_net.decoder.sigma is not None else [])

    def forward(self, image: Tensor) -> tuple[Tensor, ...]:
        with torch.no_grad():
            out = self.depth_net(image, scales=(0,))[0]
        sigma = () if out.sigma is None else (out.sigma,)
        if out.prob is None:
            return (out.disp, *sigma)
        if not self.uncertainty:
            return (out.disp, out.prob, out.bins, *sigma)
        prob, bins = out.prob, out.bins
        if bins.dim() == 1:
            bins = bins[None].expand(prob.shape[0], -1)
        entropy = -(prob * torch.log(prob.clamp_min(1e-30))).sum(1, keepdim=True)
        spread = (bins if bins.dim() == 4 else bins[:, :, None, None]) - out.disp  # per-pixel or per-image bins
        std = (prob * spread * spread).sum(1, keepdim=True).clamp_min(0).sqrt()
        return (out.disp, prob, bins, entropy, std, *sigma)


def export_torchscript(depth_net: DepthNet, path: str | Path, height: int, width: int) -> Path:
    """Trace the depth net at ``height × width`` and save it; returns the path. Its outputs are
    ``disp`` and, for discrete heads, ``prob`` and ``bins``; ``sigma`` last where the decoder predicts one.

    The file appears under ``path`` only complete and verified (written to a temporary name in the
    same folder, loaded back and run against the eager module, then renamed): a full disk or a
    failed check leaves no file, or the earlier one, behind.

    Raises:
        WriteError: the file could not be written (its message names it and says why).
        AssertionError: the saved file does not reproduce the eager module.
    """
    module = ExportableDepthNet(depth_net, uncertainty=False).eval()
    example = torch.rand(1, 3, height, width)
    with torch.no_grad():
        traced = torch.jit.trace(module, example, check_trace=False)
        want = module(example)
    buffer = io.BytesIO()
    torch.jit.save(traced, buffer)

    def verify(tmp: Path) -> None:
        with torch.no_grad():
            got = torch.jit.load(str(tmp))(example)
        for name, g, w in zip(module.output_names(), got, want):
            if not torch.allclose(g, w, atol=1e-5):
                raise AssertionError(f"{path}: the saved TorchScript's {name} differs from the eager model's")

    path = Path(path)
    atomic_write_bytes(path, buffer.getvalue(), verify)
    return path


def export_onnx(depth_net: DepthNet, path: str | Path, height: int, width: int, opset: int = ONNX_OPSET, metadata: dict | None = None,
                check: bool = True) -> tuple[Path, dict[str, float] | None]:
    """Export to ONNX at ``height × width`` with a dynamic batch; ``metadata`` (strings) goes into the
    model's ``metadata_props`` (the depth range, the head, the resolution).

    The file appears under ``path`` only complete and verified: written to a temporary name in the
    same folder, checked with ``onnx.checker`` and, with ``check`` and onnxruntime installed, run
    against the eager module (:func:`check_onnx`), then renamed.

    Returns:
        ``(path, {output: max |difference|})``; ``None`` instead of the differences when they were
        not measured (``check=False`` or no onnxruntime).

    Raises:
        WriteError: the file could not be written (its message names it and says why).
        AssertionError: onnxruntime's outputs differ from the eager module's.
    """
    module = ExportableDepthNet(depth_net, uncertainty=True).eval()
    names = module.output_names()
    batch = torch.export.Dim("batch", min=1, max=1024)
    path = Path(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the exporter's deprecation chatter on Lightning's and torch's own modules
        program = torch.onnx.export(module, (torch.rand(2, 3, height, width),), None, dynamo=True, opset_version=opset,
                                    input_names=["image"], output_names=names, dynamic_shapes={"image": {0: batch}}, verbose=False)
    model = program.model_proto
    for key, value in (metadata or {}).items():
        entry = model.metadata_props.add()
        entry.key, entry.value = str(key), value if isinstance(value, str) else json.dumps(value)
    import onnx

    errors: dict[str, float] | None = None

    def verify(tmp: Path) -> None:
        nonlocal errors
        onnx.checker.check_model(str(tmp))
        if check and importlib.util.find_spec("onnxruntime") is not None:
            errors = check_onnx(depth_net, tmp, height, width)

    atomic_write_bytes(path, model.SerializeToString(), verify)
    return path, errors


def check_onnx(depth_net: DepthNet, path: str | Path, height: int, width: int, batch: int = 2, atol: float = 1e-4, seed: int = 0) -> dict[str, float]:
    """Run the exported file with onnxruntime on a random batch and compare every output with the
    eager module's: ``{output: max |difference|}``; ``AssertionError`` above ``atol``."""
    import numpy as np
    import onnxruntime as ort

    module = ExportableDepthNet(depth_net, uncertainty=True).eval()
    image = torch.rand(batch, 3, height, width, generator=torch.Generator().manual_seed(seed))
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    got = session.run(None, {session.get_inputs()[0].name: image.numpy()})
    want = module(image)
    errors = {o.name: float(np.abs(g - w.numpy()).max()) for o, g, w in zip(session.get_outputs(), got, want)}
    bad = {k: v for k, v in errors.items() if not v <= atol}
    if bad:
        raise AssertionError(f"{path}: onnxruntime differs from the eager model by more than {atol}: {bad}")
    return errors
