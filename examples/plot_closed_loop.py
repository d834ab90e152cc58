#!/usr/bin/env python3
"""Plot closed-loop runs of one FMU in several fidelities (the main job's picture).

usage: plot_closed_loop.py --title TITLE --out OUT.png LABEL=RUN.csv [LABEL=RUN.csv ...]

Each CSV is one run written by a scene's closed_loop.py --csv (columns t,
de[i]..., du[i]..., and the tip deviations tip.dx, tip.dy[, tip.dz] [m]). The
figure has one panel per joint deviation δe_i [mrad] and one per tip
deviation component [mm], every fidelity overlaid with the legend inside.
"""
import argparse
import csv
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def read(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    head, data = rows[0], [[float(x) for x in r] for r in rows[1:] if r]
    cols = {name: [r[k] for r in data] for k, name in enumerate(head)}
    return head, cols


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--title", required=True, help="figure title (name the scene)")
    p.add_argument("--out", required=True, help="PNG file to write")
    p.add_argument("runs", nargs="+", help="LABEL=CSV")
    a = p.parse_args(argv)
    runs = []
    for spec in a.runs:
        label, sep, path = spec.partition("=")
        if not sep:
            p.error(f"`{spec}`: expected LABEL=CSV")
        runs.append((label, *read(path)))
    head = runs[0][1]
    tcol = head[0]
    de = [c for c in head if c.startswith("de[")]
    tip = [c for c in head if c.startswith("tip.d")]
    panels = [(c, 1e3, "mrad") for c in de] + [(c, 1e3, "mm") for c in tip]
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 2.2 * len(panels)), sharex=True)
    for ax, (name, scale, unit) in zip(axes, panels):
        for style, (label, _, cols) in zip(["-", "--", ":", "-."], runs):
            if name in cols:
                ax.plot(cols[tcol], [scale * v for v in cols[name]], style, label=label)
        ax.set_ylabel(f"{name} [{unit}]")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(a.title)
    fig.tight_layout()
    fig.savefig(a.out, dpi=110)
    print(f"plot_closed_loop: wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
