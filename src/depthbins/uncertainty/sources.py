"""Per-pixel uncertainty: the sources that evaluation scores (AUSE/AURG) and prediction writes.

A *source* is one function of :class:`UncertaintyInputs` that returns a ``(B, 1, H, W)`` map
(larger = less certain), registered with :func:`uncertainty_source`; a new one (a log-variance
head, an ensemble) is one more decorated function. Those that read the probability volume exist for
the discrete heads only; ``post`` needs a second forward pass on the mirrored image.

- ``entropy``: ``−Σₙ Pₙ log Pₙ`` (nats): 0 for a one-hot volume, ``log N`` for a uniform one;
- ``std``: the standard deviation of the bins under ``P`` (normalised disparity, the bins' space);
- ``depth_std``: the same in metres, the bins taken through the run's depth conversion
  (``DepthNet.to_depth``): ``sqrt(Σₙ Pₙ (zₙ − z̄)²)`` with ``zₙ`` the depth of bin ``n`` and
  ``z̄ = Σₙ Pₙ zₙ`` — the unit a user thresholds on;
- ``post``: Poggi et al.'s post-processing uncertainty ``|d − flip(d_flipped)|`` on the scaled
  disparity of the image and of its mirror (their definition, not min–max normalised). It ranks
  pixels for every head, the continuous one included. The depth it is scored against is the one
  evaluation uses: the image's own prediction, or with ``post_process=true`` Monodepth2's blend of
  the two passes (Poggi's "Post" row).

The trainable ones (Poggi et al.'s other rows; :mod:`depthbins.losses.likelihood`):

- ``log``: the σ of a model trained with ``trained_uncertainty=log`` (a photometric scale);
- ``self``: the σ of a Self-Teaching student (``trained_uncertainty=self``; normalised disparity);
- ``drop``: the standard deviation of the scaled disparity over ``drop_samples`` passes with the
  decoder's dropout on (``trained_uncertainty=drop`` trains with it; with dropout 0 the passes agree and the
  source is 0);
- ``boot`` / ``snap``: the standard deviation of the scaled disparity over an ensemble of checkpoints
  (``ensemble=[…]`` beside ``ckpt_path``: independently seeded runs, or snapshots of one run — the
  computation is the same, the name says which);
- ``boot+log``, ``snap+log``, ``boot+self``, ``snap+self``: an ensemble of Log or Self models,
  ``sqrt(var_i d_i + Σ_i σ_i'²)`` with ``σ_i'`` each member's σ in scaled disparity — the variance of
  the members' disparities plus the sum of their predicted variances, as mono-uncertainty's
  ``generate_maps.py`` combines them (the mixture's predictive variance, ``var + mean σ²``, would be
  the other reading). The spreads of ``drop``, ``boot`` and ``snap`` are the unbiased standard
  deviation (``torch.var``'s default there), 0 for a single pass or member.

With ``drop`` or an ensemble among the sources, the depth that evaluation scores is the mean scaled
disparity over the passes or members (Poggi's); the other sources read the plain pass of ``ckpt_path``.
Each source with a distribution over depth is also scored for calibration
(:mod:`depthbins.metrics.calibration`): ``depth_std`` through the volume itself, ``log`` / ``self``
as a Laplacian of scale σ (normalised disparity, for ``log`` a reading: its σ scales the photometric
error), the sampled and combined sources as a Gaussian, all in scaled disparity.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import torch
from torch import Tensor


def entropy(prob: Tensor) -> Tensor:
    """``(B, N, H, W)`` → ``(B, 1, H, W)``: ``−Σₙ Pₙ log Pₙ`` (nats; ``0 log 0 = 0``).

    One ``log`` pass, the product in place and a sum that skips NaN — which here comes only from
    ``0 · log 0`` (a NaN volume already makes the disparity NaN, which evaluation reports): fewer
    passes over the volume than ``torch.special.entr``, the same values to float32 round-off."""
    return torch.log(prob).mul_(prob).nansum(1, keepdim=True).neg_()


def _per_image_bins(bins: Tensor, batch: int) -> Tensor:
    """``(B, N)`` from per-image ``(B, N)`` or shared ``(N,)`` bins; per-pixel ``(B, N, H, W)`` bins as they are."""
    return bins if bins.dim() in (2, 4) else bins[None].expand(batch, -1)


def volume_moments(prob: Tensor, values: Tensor) -> Tensor:
    """The standard deviations of ``K`` per-bin quantities under ``P``, in one read of the volume.

    Args:
        prob: ``(B, N, H, W)`` probability volume.
        values: ``(B, K, N)`` one row per quantity (the bins, their depths…), or ``(B, K, N, H, W)`` per pixel.

    Returns:
        ``(B, K, H, W)``: ``sqrt(Σₙ pₙ (vₙ − v̄)²)`` with ``v̄ = Σₙ pₙ vₙ``, in ``prob``'s dtype, where
        ``pₙ = Pₙ / Σₘ Pₘ`` (a float32 softmax sums to 1 only to round-off, and for a sharp
        distribution that round-off would otherwise be most of its variance).

    The zeroth, first and second moments of all ``K`` rows come from one matrix product per image,
    ``(1 + 2K, N) @ (N, HW)``, in float64 (``E[v²] − E[v]²`` would cancel in float32 for a sharp
    distribution), each row centred on its bins' mean first; equal to the two-pass form in float64.
    One image at a time keeps its float64 copy of the volume in cache.
    """
    if prob.dim() != 4 or values.shape[0] != prob.shape[0] or values.shape[2] != prob.shape[1] or values.dim() not in (3, 5):
        raise ValueError(f"volume_moments takes prob (B, N, H, W) and values (B, K, N) or (B, K, N, H, W), got {tuple(prob.shape)} and {tuple(values.shape)}")
    B, N, H, W = prob.shape
    K = values.shape[1]
    out = prob.new_empty(B, K, H, W)
    if values.dim() == 5:  # per-pixel values: the same moments pixel by pixel, in two passes
        for i in range(B):
            p, v = prob[i].double(), values[i].double()
            p = p / p.sum(0)
            out[i] = (p * (v - (p * v).sum(1, keepdim=True)).square()).sum(1).clamp_min_(0).sqrt_()
        return out
    v = values.double()
    v = v - v.mean(2, keepdim=True)
    rows = torch.cat([torch.ones_like(v[:, :1]), v, v * v], 1)  # (B, 1 + 2K, N)
    for i in range(B):
        m = rows[i] @ prob[i].reshape(N, H * W).double()  # (1 + 2K, HW)
        mean = m[1 : 1 + K] / m[:1]
        var = m[1 + K :] / m[:1] - mean * mean
        out[i] = var.clamp_min_(0).sqrt_().view(K, H, W)
    return out


def bin_std(prob: Tensor, bins: Tensor) -> Tensor:
    """``(B, N, H, W)``, bins ``(B, N)``, ``(N,)`` or per pixel ``(B, N, H, W)`` → ``(B, 1, H, W)``:
    ``sqrt(Σₙ Pₙ (bₙ − d)²)``, d the soft-argmax."""
    return volume_moments(prob, _per_image_bins(bins, prob.shape[0])[:, None])


@dataclass
class UncertaintyInputs:
    """What the sources read, at the network's resolution.

    Attributes:
        scaled: ``(B, 1, H, W)`` scaled disparity of the image's own pass.
        prob: ``(B, N, H, W)`` probability volume (discrete heads), else ``None``.
        bins: ``(B, N)``, ``(N,)`` or per-pixel ``(B, N, H, W)`` bins in normalised disparity (discrete heads), else ``None``.
        to_depth: the run's conversion, normalised disparity → ``(scaled disparity, depth)``.
        scaled_flipped: ``(B, 1, H, W)`` scaled disparity of the mirrored image, mirrored back
            (when a source needs it), else ``None``.
        sigma: ``(B, 1, H, W)`` the decoder's σ (normalised disparity for ``self``), else ``None``.
        samples: ``(B, M, H, W)`` scaled disparities of the dropout passes or the ensemble's members.
        sigmas: ``(B, M, H, W)`` the members' σ (the ``+log`` / ``+self`` combinations), else ``None``.
    """

    scaled: Tensor
    prob: Tensor | None = None
    bins: Tensor | None = None
    to_depth: Callable[[Tensor], tuple[Tensor, Tensor]] | None = None
    scaled_flipped: Tensor | None = None
    sigma: Tensor | None = None
    samples: Tensor | None = None
    sigmas: Tensor | None = None
    _stds: Tensor | None = field(default=None, init=False, repr=False)

    def scaled_spread(self, sigma: Tensor) -> Tensor:
        """A spread in normalised disparity (σ) in scaled disparity: times ``max_disp − min_disp``."""
        zero = torch.zeros_like(sigma)
        return self.to_depth(sigma)[0] - self.to_depth(zero)[0]

    def volume_stds(self) -> Tensor:
        """``(B, K, H, W)``: the bins' standard deviation in normalised disparity, and (with
        ``to_depth``) in metres, computed together once for ``std`` and ``depth_std``
        (:func:`volume_moments`)."""
        if self._stds is None:
            bins = _per_image_bins(self.bins, self.prob.shape[0]).to(self.prob.dtype)
            rows = [bins] if self.to_depth is None else [bins, self.to_depth(bins)[1]]
            self._stds = volume_moments(self.prob, torch.stack(rows, 1))
        return self._stds


@dataclass(frozen=True)
class UncertaintySource:
    """A registered source: ``fn(inputs) → (B, 1, H, W)``; what it needs (the volume, a mirrored
    pass, the trained σ of ``sigma`` = ``log`` | ``self``, ``samples`` = ``dropout`` | ``ensemble``
    passes); and ``distribution(inputs, scored)``, the distribution over depth it stands for
    (:mod:`depthbins.metrics.calibration`) with ``scored`` the scaled disparity evaluation scores,
    or ``None`` for a source that only ranks."""

    name: str
    fn: Callable[[UncertaintyInputs], Tensor]
    needs_volume: bool = False
    needs_flip: bool = False
    unit: str = ""
    sigma: str | None = None
    samples: str | None = None
    distribution: Callable | None = None


#: Every source by name (:func:`uncertainty_source` adds to it).
SOURCES: dict[str, UncertaintySource] = {}


def uncertainty_source(name: str, *, needs_volume: bool = False, needs_flip: bool = False, unit: str = "", sigma: str | None = None,
                       samples: str | None = None, distribution: Callable | None = None):
    """Register ``fn(inputs) -> (B, 1, H, W)`` as the source ``name`` (see :class:`UncertaintySource`)."""

    def register(fn: Callable[[UncertaintyInputs], Tensor]) -> Callable[[UncertaintyInputs], Tensor]:
        SOURCES[name] = UncertaintySource(name, fn, needs_volume, needs_flip, unit, sigma, samples, distribution)
        return fn

    return register


def _volume_distribution(x: UncertaintyInputs, scored: Tensor):
    from depthbins.uncertainty.distributions import BinVolume

    return BinVolume(x.prob, x.to_depth(_per_image_bins(x.bins, x.prob.shape[0]).to(x.prob.dtype))[1])


def _laplace_distribution(x: UncertaintyInputs, scored: Tensor):
    from depthbins.uncertainty.distributions import Laplace

    return Laplace(scored, x.scaled_spread(x.sigma))


def _gaussian_distribution(x: UncertaintyInputs, scored: Tensor):
    from depthbins.uncertainty.distributions import Gaussian

    return Gaussian(x.samples.mean(1, keepdim=True), _sample_std(x))


def _combined_distribution(x: UncertaintyInputs, scored: Tensor):
    from depthbins.uncertainty.distributions import Gaussian

    return Gaussian(x.samples.mean(1, keepdim=True), _combined(x))


def _sample_var(samples: Tensor) -> Tensor:
    """The unbiased variance over dim 1 in float64, 0 for a single sample."""
    samples = samples.double()
    if samples.shape[1] < 2:
        return torch.zeros_like(samples[:, :1])
    return samples.var(1, keepdim=True, unbiased=True)


def _sample_std(x: UncertaintyInputs) -> Tensor:
    return _sample_var(x.samples).sqrt().to(x.samples.dtype)


def _combined(x: UncertaintyInputs) -> Tensor:
    spread = x.scaled_spread(x.sigmas).double()
    return (_sample_var(x.samples) + spread.square().sum(1, keepdim=True)).sqrt().to(x.samples.dtype)


@uncertainty_source("entropy", needs_volume=True, unit="nats")
def _entropy(x: UncertaintyInputs) -> Tensor:
    return entropy(x.prob)


@uncertainty_source("std", needs_volume=True, unit="normalised disparity")
def _std(x: UncertaintyInputs) -> Tensor:
    return x.volume_stds()[:, :1]


@uncertainty_source("depth_std", needs_volume=True, unit="m", distribution=_volume_distribution)
def _depth_std(x: UncertaintyInputs) -> Tensor:
    if x.to_depth is None:
        raise ValueError("depth_std needs the run's depth conversion (UncertaintyInputs.to_depth)")
    return x.volume_stds()[:, 1:]


@uncertainty_source("post", needs_flip=True, unit="scaled disparity")
def _post(x: UncertaintyInputs) -> Tensor:
    return (x.scaled - x.scaled_flipped).abs()


@uncertainty_source("log", unit="photometric scale", sigma="log", distribution=_laplace_distribution)
def _log(x: UncertaintyInputs) -> Tensor:
    return x.sigma


@uncertainty_source("self", unit="normalised disparity", sigma="self", distribution=_laplace_distribution)
def _self(x: UncertaintyInputs) -> Tensor:
    return x.sigma


@uncertainty_source("drop", unit="scaled disparity", samples="dropout", distribution=_gaussian_distribution)
def _drop(x: UncertaintyInputs) -> Tensor:
    return _sample_std(x)


for _name in ("boot", "snap"):
    uncertainty_source(_name, unit="scaled disparity", samples="ensemble", distribution=_gaussian_distribution)(_sample_std)
    for _kind in ("log", "self"):
        uncertainty_source(f"{_name}+{_kind}", unit="scaled disparity", sigma=_kind, samples="ensemble", distribution=_combined_distribution)(_combined)


#: What ``uncertainty=auto`` means: the volume's sources for a discrete head, none for the continuous one.
VOLUME_SOURCES = tuple(name for name, s in SOURCES.items() if s.needs_volume)


@dataclass(frozen=True)
class Trained:
    """What a model offers beyond its head: ``sigma`` — the σ it was trained with (``log`` |
    ``self`` | ``None``); ``dropout`` — its decoder's dropout probability; ``ensemble`` — an
    ensemble of checkpoints was given (``None``: no ensemble)."""

    sigma: str | None = None
    dropout: float = 0.0
    ensemble: int | None = None


def resolve_sources(requested, discrete: bool, head: str = "this head", trained: Trained | None = None) -> tuple[str, ...]:
    """The source names of an ``uncertainty=`` value: ``auto`` (default: the volume's sources for a
    discrete head, the trained σ, ``drop`` for a model with dropout, ``boot`` for an ensemble),
    ``all`` (every source the model has, ``post`` included), ``none``, a name, a comma-separated
    string or a list. Raises ``ValueError`` naming an unknown source, or one the model lacks (a
    volume source of the continuous head, ``log`` of a model trained without it, ``boot`` without
    an ensemble), with the sources it has."""
    trained = trained or Trained()

    def has(s: UncertaintySource) -> bool:
        return ((discrete or not s.needs_volume) and (s.sigma is None or s.sigma == trained.sigma)
                and (s.samples != "ensemble" or trained.ensemble is not None) and (s.samples != "dropout" or trained.ensemble is None))

    if requested is None or requested == "auto":
        names = list(VOLUME_SOURCES if discrete else ())
        names += [trained.sigma] if trained.sigma else []
        names += ["drop"] if trained.dropout and trained.ensemble is None else []
        names += [n for n in ("boot", f"boot+{trained.sigma}") if n in SOURCES] if trained.ensemble is not None else []
        return tuple(names)
    if requested == "all":
        return tuple(n for n, s in SOURCES.items() if has(s) and not (s.samples == "ensemble" and n.startswith("snap"))
                     and not (s.samples == "dropout" and not trained.dropout))
    if isinstance(requested, str):
        requested = [] if requested in ("none", "") else [r.strip() for r in requested.split(",") if r.strip()]
    names = tuple(dict.fromkeys(str(r) for r in requested))  # order kept, duplicates dropped
    unknown = [n for n in names if n not in SOURCES]
    if unknown:
        raise ValueError(f"uncertainty={','.join(unknown)}: unknown source; choose from {', '.join(SOURCES)} (or auto, none)")
    if not discrete:
        volume = [n for n in names if SOURCES[n].needs_volume]
        if volume:
            offered = ", ".join(n for n, s in SOURCES.items() if has(s))
            raise ValueError(f"uncertainty={','.join(volume)} reads a probability volume, which {head} does not have; its sources: {offered}")
    missing = [n for n in names if not has(SOURCES[n])]
    if missing:
        offered = ", ".join(n for n, s in SOURCES.items() if has(s))
        why = []
        for n in missing:
            s = SOURCES[n]
            if s.sigma is not None and s.sigma != trained.sigma:
                why.append(f"{n} reads the σ of a model trained with trained_uncertainty={s.sigma}"
                           + (f" (this one was trained with trained_uncertainty={trained.sigma})" if trained.sigma else " (this one predicts no σ)"))
            elif s.samples == "ensemble":
                why.append(f"{n} evaluates an ensemble: give ensemble=[<checkpoint>, …] (the members besides ckpt_path)")
            else:
                why.append(f"{n} samples one model's dropout; it does not combine with an ensemble")
        raise ValueError(f"uncertainty={','.join(missing)}: " + "; ".join(why) + f". This model's sources: {offered}")
    if sum(1 for n in names if SOURCES[n].samples) and len({SOURCES[n].samples for n in names if SOURCES[n].samples}) > 1:
        raise ValueError("uncertainty: drop and an ensemble's sources do not combine in one evaluation")
    return names


def needs_volume(names: Sequence[str]) -> bool:
    return any(SOURCES[n].needs_volume for n in names)


def needs_flip(names: Sequence[str]) -> bool:
    return any(SOURCES[n].needs_flip for n in names)


def needs_samples(names: Sequence[str]) -> str | None:
    """``dropout``, ``ensemble`` or ``None``: which repeated passes the sources need."""
    kinds = {SOURCES[n].samples for n in names} - {None}
    return next(iter(kinds)) if kinds else None


def calibrated(names: Sequence[str]) -> tuple[str, ...]:
    """The sources among ``names`` that stand for a distribution over depth (scored for calibration)."""
    return tuple(n for n in names if SOURCES[n].distribution is not None)


def distributions(names: Sequence[str], inputs: UncertaintyInputs, scored: Tensor) -> dict:
    """``{name: Distribution}`` (:mod:`depthbins.metrics.calibration`) of the calibrated sources among
    ``names``, with ``scored (B, 1, H, W)`` the scaled disparity evaluation scores."""
    return {n: SOURCES[n].distribution(inputs, scored) for n in calibrated(names)}


def compute_sources(names: Sequence[str], inputs: UncertaintyInputs) -> dict[str, Tensor]:
    """``{name: (B, 1, H, W)}`` for every requested source."""
    return {n: SOURCES[n].fn(inputs) for n in names}
