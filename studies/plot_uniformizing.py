"""The curves of ``docs/uniformizing.md`` from ``studies/uniformizing_study.py`` outputs.

    python -m studies.plot_uniformizing studies/records/uniformizing/*.json --out docs/img/uniformizing.png

Panels over training steps (for continuous-head runs: the pinned share, the spread and the
photometric gradient instead), one line per run (named by the file): the disparity spread within
images (0 = constant depth), the mean max-probability of the volume (1/N = uniform), and the sizes of
the photometric and the uniformizing gradients at the logits' bias; and a markdown table of the
final test AbsRel against the constant-depth predictor (printed).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path



def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    import matplotlib

    matplotlib.use("Agg")  # a file, not a display
    import matplotlib.pyplot as plt

    runs = {p.stem: json.loads(p.read_text()) for p in args.runs}
    runs = {k: v for k, v in runs.items() if "records" in v}
    if all(run["args"]["strategy"] == "continuous" for run in runs.values()):  # no volume: the sigmoid's health
        panels = [("health/pinned", "share of pixels pinned at a bound", "linear"), ("health/disp_spread", "disparity spread in an image", "linear"),
                  ("grad_b/photometric", "|grad| photometric (last conv's bias)", "log")]
    else:
        panels = [("health/disp_spread", "disparity spread in an image", "linear"), ("health/max_prob", "mean max probability", "linear"),
                  ("grad_b/photometric", "|grad| photometric (logits bias)", "log"), ("grad_b/uniformizing", "|grad| α3·L_u (logits bias)", "log")]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.5 * len(panels), 3.8))
    for ax, (key, title, scale) in zip(axes, panels):
        for name, run in runs.items():
            steps = [r["step"] for r in run["records"] if key in r]
            values = [r[key] for r in run["records"] if key in r]
            if values:
                ax.plot(steps, values, label=name, lw=1.2)
        ax.set_title(title, fontsize=10)
        ax.set_yscale(scale)
        ax.set_xlabel("step")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")
    print("| run | norm | lr | test AbsRel | constant-depth | ratio | RMSE | δ<1.25 | final spread | final max p |")
    print("|---|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for name, run in runs.items():
        t, a, last = run["test"], run["args"], run["records"][-1]
        norm = a["norm"] if a["strategy"] != "continuous" else "–"
        maxp = f"{last['health/max_prob']:.3f}" if "health/max_prob" in last else "–"
        print(f"| {name} | {norm} | {a['lr']:g} | {t['abs_rel']:.3f} | {t['const_abs_rel']:.3f} | {t['abs_rel'] / t['const_abs_rel']:.2f} "
              f"| {t['rmse']:.2f} | {t['a1']:.3f} | {last['health/disp_spread']:.3f} | {maxp} |")


if __name__ == "__main__":
    main()
