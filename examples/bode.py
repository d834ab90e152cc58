#!/usr/bin/env python3
"""Bode plot of `flexplant bode` results: DIR/bode_t*.csv (and margins.csv) -> DIR/bode.png.

usage: bode.py DIR [--title TITLE]

Magnitude [dB] and phase [deg] against a logarithmic frequency axis [rad/s],
one colour per frozen time; the open loop L = H P (solid) when the CSV has it,
the plant P (dashed) otherwise or in addition; gain crossovers marked.
"""
import argparse
import csv
import glob
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def read(path):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return {k: [float(r[k]) for r in rows] for k in rows[0]}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("dir")
    p.add_argument("--title", default="flexplant bode")
    a = p.parse_args(argv)
    files = sorted(glob.glob(os.path.join(a.dir, "bode_t*.csv")))
    if not files:
        raise SystemExit(f"bode.py: no bode_t*.csv in {a.dir}")
    margins = []
    mpath = os.path.join(a.dir, "margins.csv")
    if os.path.exists(mpath):
        with open(mpath) as f:
            margins = list(csv.DictReader(f))
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 6.5))
    for k, path in enumerate(files):
        d = read(path)
        t = os.path.basename(path)[len("bode_t"):-len(".csv")].replace("p", ".")
        c = f"C{k}"
        has_loop = "loop_mag_db" in d
        ax1.semilogx(d["omega"], d["plant_mag_db"], c, ls="--" if has_loop else "-", lw=1,
                     label=f"plant P, t = {t} s")
        ax2.semilogx(d["omega"], d["plant_phase_deg"], c, ls="--" if has_loop else "-", lw=1)
        if has_loop:
            ax1.semilogx(d["omega"], d["loop_mag_db"], c, lw=1.6, label=f"open loop L = H P, t = {t} s")
            ax2.semilogx(d["omega"], d["loop_phase_deg"], c, lw=1.6)
            for m in margins:
                if m["kind"] == "gain" and abs(float(m["time"]) - float(t)) < 1e-12:
                    w, pm = float(m["omega"]), float(m["phase_margin_deg"])
                    ax1.plot([w], [0.0], "o", color=c, ms=4)
                    ax1.annotate(f"PM {pm:.1f}°", (w, 0.0), textcoords="offset points",
                                 xytext=(4, 6 + 10 * k), fontsize=7, color=c)
    ax1.axhline(0.0, color="k", lw=0.5)
    for y in (-180.0, -540.0, 180.0):
        ax2.axhline(y, color="k", lw=0.5, ls=":")
    ax1.set_ylabel("magnitude [dB]")
    ax2.set_ylabel("phase [deg]")
    ax2.set_xlabel("frequency [rad/s]")
    ax1.grid(True, which="both", alpha=0.3)
    ax2.grid(True, which="both", alpha=0.3)
    ax1.legend(loc="lower left", fontsize=8)
    ax1.set_title(a.title)
    fig.tight_layout()
    out = os.path.join(a.dir, "bode.png")
    fig.savefig(out, dpi=120)
    print(f"bode.py: wrote {out}")


if __name__ == "__main__":
    main()
