"""Benchmark: per-sample loading time per worker on 1242x375 JPEGs at 416x128, for the exact
(chained PIL LANCZOS) and fast (OpenCV INTER_AREA, reduced JPEG decode) resamplers, the batched
colour jitter's cost per sample on this CPU, and the fast resampler's difference to exact.

Generates a small full-size synthetic KITTI tree under data/bench_kitti on first use.
Prints figures; asserts nothing.   Usage: python bench/loader.py [--samples N]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    from depthbins.data.augment import FrameColorJitter
    from depthbins.data.kitti.layout import image_path
    from depthbins.data.kitti.raw_dataset import KittiRawDataset
    from depthbins.data.kitti.splits import read_split_file
    from depthbins.data.resample import decode_image, exact_pyramid, fast_pyramid
    from depthbins.data.synthetic.generator import SynthConfig, generate_dataset

    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=60)
    ap.add_argument("--root", default=str(ROOT / "data" / "bench_kitti"))
    args = ap.parse_args()
    torch.set_num_threads(1)  # one worker = one core
    root = Path(args.root)
    if not (root / "splits" / "train_files.txt").is_file():
        print(f"generating full-size synthetic KITTI at {root} …")
        generate_dataset(SynthConfig(root=str(root), drives=3, frames=25, test_drives=1, image_scale=1.0, azimuth_step=0.35))
    entries = read_split_file(root / "splits" / "train_files.txt")
    H, W = 128, 416
    print(f"\nLoader, 1242x375 JPEG -> {W}x{H}, frames 0/-1/+1, target pyramid of 4 scales, sources at scale 0, one process")
    results = {}
    for resampler in ("exact", "fast"):
        ds = KittiRawDataset(root, entries, H, W, is_train=True, resampler=resampler)
        for i in range(5):
            ds[i]
        times = []
        for i in range(args.samples):
            t0 = time.perf_counter()
            ds[i % len(ds)]
            times.append(time.perf_counter() - t0)
        results[resampler] = statistics.median(times)
    # data.cache_dir: the first pass decodes, resizes and writes; a later pass with the same flips
    # reads the stored pyramids back
    import tempfile

    with tempfile.TemporaryDirectory(dir=root.parent) as cache_dir:
        ds = KittiRawDataset(root, entries, H, W, is_train=True, resampler="exact", cache_dir=cache_dir)
        cold, warm = [], []
        for timings in (cold, warm):
            for i in range(args.samples):
                t0 = time.perf_counter()
                ds[i % len(ds)]
                timings.append(time.perf_counter() - t0)
        results["exact, cache: 1st pass"] = statistics.median(cold)
        results["exact, cache: warm"] = statistics.median(warm)
    # Monodepth2's pipeline, same machine: PIL decode, chained LANCZOS (3 frames x 4 scales from
    # the native image), torchvision ColorJitter on every image incl. the native one, to_tensor.
    from PIL import Image
    from torchvision import transforms

    to_tensor = transforms.ToTensor()
    md2 = {"augmented": [], "plain": []}
    for mode in md2:
        for i in range(min(args.samples, 40)):
            e = entries[i % len(entries)]
            t0 = time.perf_counter()
            cj = transforms.ColorJitter((0.8, 1.2), (0.8, 1.2), (0.8, 1.2), (-0.1, 0.1))
            for f in (0, -1, 1):
                img = Image.open(image_path(root, e.folder, e.frame + f, e.side)).convert("RGB")
                pyr = [img]
                for s in range(4):
                    pyr.append(pyr[-1].resize((W // 2**s, H // 2**s), Image.LANCZOS))
                for im in pyr:
                    to_tensor(im)
                    if mode == "augmented":
                        to_tensor(cj(im))
            md2[mode].append(time.perf_counter() - t0)
    md2 = {k: statistics.median(v) for k, v in md2.items()}
    jitter = FrameColorJitter()
    frames = torch.rand(12, 3, 3, H, W)
    for _ in range(2):
        jitter(frames)
    t0 = time.perf_counter()
    for _ in range(5):
        jitter(frames)
    jitter_per_sample = (time.perf_counter() - t0) / 5 / 12
    print(f"{'':26}{'load':>9}{'+ jitter (CPU)':>16}{'vs Monodepth2':>15}")
    print(f"{'Monodepth2 pipeline':26}{md2['plain'] * 1e3:7.1f} ms{md2['augmented'] * 1e3:13.1f} ms{'1.00x':>15}")
    for name, t in results.items():
        ratio = (t + jitter_per_sample) / md2["augmented"]
        label = name if "cache" in name else name + " resampler"
        print(f"{label:26}{t * 1e3:7.1f} ms{(t + jitter_per_sample) * 1e3:13.1f} ms{ratio:14.2f}x")
    print(f"batched colour jitter on the CPU: {jitter_per_sample * 1e3:.1f} ms per sample (B=12, 3 frames; on a GPU it is negligible)")

    # Feeding a GPU: a step ~10x faster than here (10 steps/s at B=12) needs 120 samples/s; the jitter
    # runs on the GPU, so a worker's rate is 1 / (load time).
    need = 12 * 10
    print(f"\nFeeding a GPU at 10 steps/s, B=12 ({need} samples/s); one worker = one process = one core:")
    print(f"{'':26}{'samples/s/worker':>17}{'workers needed':>16}")
    for name, t in results.items():
        label = name if "cache" in name else name + " resampler"
        print(f"{label:26}{1 / t:>17.1f}{int(np.ceil(need * t)):>16d}")
    from torch.utils.data import DataLoader

    for workers in (1, 2):
        ds = KittiRawDataset(root, entries, H, W, is_train=True, resampler="fast")
        loader = DataLoader(ds, batch_size=12, shuffle=False, num_workers=workers, persistent_workers=False, prefetch_factor=2)
        it = iter(loader)
        next(it)
        t0, n = time.perf_counter(), 0
        for _ in range(min(6, len(loader) - 1)):
            n += len(next(it)["index"])
        print(f"  DataLoader, fast resampler, {workers} worker(s): {n / (time.perf_counter() - t0):.1f} samples/s (this VM has 2 cores)")

    print("\nfast vs exact resampling, grey levels (mean / max) over 20 images:")
    diffs = {s: [] for s in range(4)}
    sizes = [(H // 2**s, W // 2**s) for s in range(4)]
    for e in entries[:20]:
        p = image_path(root, e.folder, e.frame, e.side)
        native = decode_image(p)
        ex = exact_pyramid(native, sizes)
        reduced = decode_image(p, 2)
        fa = fast_pyramid(reduced, sizes)
        for s in range(4):
            d = np.abs(ex[s].astype(int) - fa[s].astype(int))
            diffs[s].append((d.mean(), d.max()))
    for s in range(4):
        arr = np.array(diffs[s])
        print(f"  scale {s} ({sizes[s][1]}x{sizes[s][0]}): {arr[:, 0].mean():.2f} / {arr[:, 1].max():.0f}")


if __name__ == "__main__":
    main()
