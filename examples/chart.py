#!/usr/bin/env python3
"""PNG of the speed-versus-accuracy chart (slide 21) from `flexplant chart`.

usage: python3 examples/chart.py DIR

Reads DIR/chart.csv (written by `flexplant chart SCENE --out DIR`, columns
method, modes, err_vs_nonlinear_m, err_vs_perturbation_m, err_v_vs_nonlinear_m,
err_v_vs_perturbation_m, cpu_s) and writes DIR/chart.png: left, the maximum
tip error [m] versus the number of modes (AMI by MDM, MAM, frozen-mode MAM,
each against the nonlinear run (solid) and against the perturbation run
(dotted); perturbation vs nonlinear as a dashed line). The error is the
transverse one (P.v) when the perturbation's position error against the
nonlinear run is more than 5x its transverse error (the second-order
foreshortening of a bent link dominates, as on the one-link spin-up), else the
position error (P.dx, P.dy): the rule of `flexplant chart`'s SVG;
right, the CPU time [s] of each run versus the number of modes (perturbation
and nonlinear as dashed lines). Needs matplotlib (e.g. in the project venv:
target/venv/bin/pip install matplotlib).
"""
import csv
import sys
from pathlib import Path


def main(directory):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = Path(directory)
    rows = list(csv.DictReader(open(d / "chart.csv")))
    pert = next(r for r in rows if r["method"] == "perturbation")
    transverse = float(pert["err_vs_nonlinear_m"]) > 5 * float(pert["err_v_vs_nonlinear_m"])
    col = "err_v_vs_{}_m" if transverse else "err_vs_{}_m"
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    colors = {"ami-mdm": "C0", "ami-mam": "C3", "ami-frozen-mam": "C2", "perturbation": "C4", "nonlinear": "0.3"}
    for method, color in colors.items():
        sel = [r for r in rows if r["method"] == method]
        if not sel:
            continue
        n = [int(r["modes"]) for r in sel]
        enl = [float(r[col.format("nonlinear")]) for r in sel]
        epm = [float(r[col.format("perturbation")]) for r in sel]
        cpu = [float(r["cpu_s"]) for r in sel]
        if method.startswith("ami"):
            ax1.semilogy(n, enl, "o-", color=color, label=f"{method} vs nonlinear")
            ax1.semilogy(n, epm, "s:", color=color, label=f"{method} vs perturbation")
            ax2.plot(n, cpu, "o-", color=color, label=method)
        else:
            if method == "perturbation":
                ax1.axhline(enl[0], ls="--", color=color, label="perturbation vs nonlinear")
            ax2.axhline(cpu[0], ls="--", color=color, label=method)
    ax1.set_xlabel("number of modes n")
    ax1.set_ylabel(f"max tip {'transverse' if transverse else 'position'} error [m]")
    ax1.legend(fontsize=7)
    ax2.set_xlabel("number of modes n")
    ax2.set_ylabel("CPU time of the run [s]")
    ax2.set_ylim(bottom=0)
    ax2.legend(fontsize=7)
    name = d.parent.name if d.parent.name != "chart" else f"{d.parent.parent.name} ({d.name})"
    fig.suptitle(f"{name}: accuracy and cost vs number of modes")
    fig.tight_layout()
    fig.savefig(d / "chart.png", dpi=90)
    print(f"wrote {d / 'chart.png'}")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
