#!/usr/bin/env python3
"""Every figure of slides 15–23 for the spatial two-link arm (issue 10), PNG + CSV.

usage: target/venv/bin/python examples/arm3d/figures.py [--out DIR] [--skip-convergence]

Writes into DIR (default examples/arm3d/figures/):
  slide15.png/.csv        tip speed of the nominal motion (FMU outputs, central
                          differences of tip.x − tip.dx …, against the issue's
                          analytic profile) and u0 of the three actuators
  slide18_{soft,stiff}.png, modes_{variant}.csv, modes_kp_{variant}.csv
                          four lowest constrained frequencies (joints locked,
                          `flexplant modes`) and the three lowest closed-loop
                          ones with Kp = ω_b² M̄ee0,ii(0) (`flexplant modes --kp`)
  slide20.png, slide22.png, loop_{variant}_{fidelity}.csv
                          δe_i and tip deviations, nonlinear vs perturbation vs
                          AMI-4 (examples/arm3d/closed_loop.py through fmpy)
  slide21.png, slide23.png, chart_{variant}.csv
                          maximum error of each tip coordinate vs number of
                          modes (AMI MDM and MAM, 1 to all, against the
                          nonlinear run; "PM": the perturbation method's) and
                          CPU time vs modes with PM and NL
                          (cargo run --release --example arm3d_chart: the plant
                          behind the FMU driven in one process)
  convergence.csv/.png    nonlinear closed loop, max |tip deviation| per axis
                          with 1, 2, 4, 8 elements per link and with maxStep
                          h/2 … h/16 (soft and stiff)
  summary.txt             the numbers of every figure
FMUs are built into target/fmu/.
"""
import argparse
import csv
import math
import os
import re
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
import closed_loop  # noqa: E402

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

SCENES = {"soft": os.path.join(HERE, "scene.toml"), "stiff": os.path.join(HERE, "stiff.toml")}
FIDELITIES = ["nonlinear", "perturbation", "ami"]
LOG = []


def say(line):
    print(line, flush=True)
    LOG.append(line)


def cargo(*args):
    subprocess.run(["cargo", *args], cwd=ROOT, check=True, stdout=subprocess.PIPE)


def build_fmu(scene, out):
    cargo("run", "--quiet", "--release", "-p", "fmu-build", "--", scene, "-o", out)
    return out


def flexplant(*args):
    p = subprocess.run([os.path.join(ROOT, "target", "release", "flexplant"), *args], cwd=ROOT,
                       capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(f"flexplant {' '.join(args)}: {p.stderr}")
    return p.stdout + p.stderr


def write_rows(path, head, rows):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(head)
        w.writerows(rows)


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# ---------------------------------------------------------------- slide 15
def speed_profile(t, v_max=None, tau=0.2, t_cruise_end=0.8, t_stop=1.0):
    """The issue's arc-length speed [m/s]: v_max (t/τ − sin(2πt/τ)/(2π)) on [0, τ], mirrored."""
    if v_max is None:
        v_max = math.hypot(0.536, 1.3) / 0.8
    if t <= 0 or t >= t_stop:
        return 0.0
    if t < tau:
        x = t / tau
        return v_max * (x - math.sin(2 * math.pi * x) / (2 * math.pi))
    if t <= t_cruise_end:
        return v_max
    return speed_profile(t_stop - t, v_max, tau, t_cruise_end, t_stop)


def slide15(fmu, out):
    from fmpy import simulate_fmu

    names = ["u0[1]", "u0[2]", "u0[3]", "tip.x", "tip.y", "tip.z", "tip.dx", "tip.dy", "tip.dz"]
    r = simulate_fmu(fmu, stop_time=1.2, output_interval=1e-3, output=names, start_values={"fidelity": 2})
    t = r["time"]
    p = np.stack([r["tip.x"] - r["tip.dx"], r["tip.y"] - r["tip.dy"], r["tip.z"] - r["tip.dz"]], axis=1)
    # The perturbation fidelity's nominal output rows are exact on its grid
    # (5 ms) and linear between: differentiate the grid samples (five-point
    # central differences, error about g^4 d4v/dt4 / 30 = 6e-6 m/s in the ramps).
    g = 0.005
    on_grid = np.abs(t / g - np.round(t / g)) < 1e-6
    t, p = t[on_grid], p[on_grid]
    r = {k: r[k][on_grid] for k in r.dtype.names}
    v = np.zeros(len(t))
    v[2:-2] = np.linalg.norm(-p[4:] + 8 * p[3:-1] - 8 * p[1:-3] + p[:-4], axis=1) / (12 * g)
    va = np.array([speed_profile(x) for x in t])
    write_rows(os.path.join(out, "slide15.csv"), ["time", "tip_speed_m_s", "tip_speed_analytic_m_s", "u0[1]", "u0[2]", "u0[3]"],
               [[f"{t[k]:.6g}", f"{v[k]:.9g}", f"{va[k]:.9g}", *(f"{r[f'u0[{i}]'][k]:.9g}" for i in (1, 2, 3))]
                for k in range(len(t))])
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    a1.plot(t, va, "k-", lw=3, alpha=0.3, label="analytic profile")
    a1.plot(t, v, "C0--", label="FMU nominal tip (differences on the 5 ms grid)")
    a1.set(xlabel="t [s]", ylabel="tip velocity [m/s]", title="Velocity profile of the manipulator tip")
    a1.legend(loc="lower center", fontsize=8)
    for i in (1, 2, 3):
        a2.plot(t, r[f"u0[{i}]"], label=f"u0[{i}]")
    a2.set(xlabel="t [s]", ylabel="u0 [N m]", title="Nominal torques u0 for the three actuators")
    a2.legend(loc="upper right", fontsize=8)
    for a in (a1, a2):
        a.grid(True, alpha=0.3)
    fig.suptitle("arm3d (soft): controlled trajectory motion A → B")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "slide15.png"), dpi=110)
    plt.close(fig)
    dv = np.abs(v[2:-2] - va[2:-2]).max()
    say(f"slide 15: v_max {v.max():.6f} m/s (analytic {va.max():.6f}), max |v_FMU − v_analytic| {dv:.2e} m/s")
    for i in (1, 2, 3):
        u = r[f"u0[{i}]"]
        k, j = int(np.argmax(u)), int(np.argmin(u))
        say(f"  u0[{i}]: max {u[k]:.3f} N m at {t[k]:.3f} s, min {u[j]:.3f} N m at {t[j]:.3f} s, u0(0) {u[0]:.3f}")


# ---------------------------------------------------------------- slide 18
def slide18(variant, fmu, out):
    omega_b = closed_loop.VARIANTS[variant][0]
    kp = closed_loop.plant_kp(fmu, omega_b)
    locked = os.path.join(out, f"modes_{variant}.csv")
    loop = os.path.join(out, f"modes_kp_{variant}.csv")
    flexplant("modes", SCENES[variant], "--out", locked)
    flexplant("modes", SCENES[variant], "--kp", ",".join(f"{k:.6g}" for k in kp), "--out", loop)
    a, b = read_csv(locked), read_csv(loop)
    t = [float(r["time"]) for r in a]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    for i in range(1, 5):
        a1.plot(t, [float(r[f"omega[{i}]"]) for r in a], label=f"ωc,{i}")
    for i in range(1, 4):
        a2.plot([float(r["time"]) for r in b], [float(r[f"omega[{i}]"]) for r in b], label=f"ω{i}")
    a1.set(xlabel="t [s]", ylabel="nat. cons. freq. [rad/s]", title="Four lowest constrained (joints locked)")
    a2.set(xlabel="t [s]", ylabel="nat. sym. freq. [rad/s]",
           title=f"Three lowest closed-loop ones (Kp = ω_b² M̄ee0,ii(0), ω_b = {omega_b:g})")
    for ax in (a1, a2):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="best")
        ax.set_xlim(0, 1.0)
    fig.suptitle(f"arm3d ({variant}): natural frequencies along the trajectory")
    fig.tight_layout()
    fig.savefig(os.path.join(out, f"slide18_{variant}.png"), dpi=110)
    plt.close(fig)

    def at(rows, time, k):
        r = min(rows, key=lambda r: abs(float(r["time"]) - time))
        return [float(r[f"omega[{i}]"]) for i in range(1, k + 1)]

    say(f"slide 18 ({variant}): Kp = {[round(k, 2) for k in kp]} N m/rad")
    for name, time in [("A", 0.0), ("B", 1.0)]:
        say(f"  at {name} (t = {time:g} s): locked {[round(x, 2) for x in at(a, time, 4)]} rad/s, "
            f"closed loop {[round(x, 3) for x in at(b, time, 3)]} rad/s")


# ---------------------------------------------------------------- slides 20, 22
def slide20(variant, fmu, out, number):
    runs = []
    for fid in FIDELITIES:
        r = closed_loop.run(fmu, variant, fid, stop_on_failure=True)
        closed_loop.write_csv(r, os.path.join(out, f"loop_{variant}_{fid}.csv"), fmt=lambda x: f"{x:.8g}")
        say(closed_loop.summary(r))
        runs.append(r)
    closed_loop.plot_slide20(runs, f"arm3d ({variant}, ω_b = {closed_loop.VARIANTS[variant][0]:g} rad/s, "
                                   f"h = {1e3 * closed_loop.VARIANTS[variant][1]:g} ms): deviations from the nominal trajectory",
                             os.path.join(out, f"slide{number}.png"))
    nl, pm, ami = runs
    for name, r in [("perturbation", pm), ("AMI-4", ami)]:
        dde = np.abs(np.array(r["de"]) - np.array(nl["de"])).max(axis=0)
        dtip = np.abs(np.array(r["tip"]) - np.array(nl["tip"])).max(axis=0)
        say(f"  {variant}: {name} vs nonlinear: max |Δδe_i| {[f'{1e3 * x:.4f}' for x in dde]} mrad, "
            f"max |Δtip| {[f'{1e3 * x:.4f}' for x in dtip]} mm")


# ---------------------------------------------------------------- slides 21, 23
def tip_err(r):
    """'x, y, z' max tip errors [mm] of a chart row."""
    return ", ".join(f"{1e3 * float(r['err_' + c + '_m']):.4f}" for c in "xyz")


def chart(variant, out, number, extra=()):
    omega_b, h = closed_loop.VARIANTS[variant]
    path = os.path.join(out, f"chart_{variant}.csv")
    extra = list(extra) + (["--grid", str(closed_loop.GRID[variant])] if closed_loop.GRID[variant] else [])
    cargo("run", "--quiet", "--release", "--example", "arm3d_chart", "--", SCENES[variant], "--omega-b", str(omega_b),
          "--step", str(h), "--out", path, *extra)
    tab = os.path.join(out, f"chart_{variant}_tabulated.csv")
    cargo("run", "--quiet", "--release", "--example", "arm3d_chart", "--", SCENES[variant], "--omega-b", str(omega_b),
          "--step", str(h), "--tabulated", "--out", tab, *extra)
    rows = read_csv(path)
    rows_tab = read_csv(tab)
    pm = next(r for r in rows if r["method"] == "perturbation")
    nl = next(r for r in rows if r["method"] == "nonlinear")
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 4.6))
    for c, coord in enumerate("xyz"):
        for method, style in [("ami-mdm", "o-"), ("ami-mam", "s--")]:
            sel = [r for r in rows if r["method"] == method and not r["failed_at_s"]]
            a1.semilogy([int(r["modes"]) for r in sel], [1e3 * float(r[f"err_{coord}_m"]) for r in sel], style,
                        color=f"C{c}", label=f"{coord}tip, {method[4:].upper()}", ms=4)
        a1.semilogy([0], [1e3 * float(pm[f"err_{coord}_m"])], "*", color=f"C{c}", ms=12, label=f"{coord}tip, PM")
    failed = [r for r in rows if r["failed_at_s"]]
    nmax = max(int(r["modes"]) for r in rows if r["method"].startswith("ami"))
    a1.set_xticks([0] + list(range(2, nmax + 1, 2)), ["PM"] + [str(k) for k in range(2, nmax + 1, 2)])
    a1.set(xlabel="number of modes", ylabel="maximum error [mm]",
           title="Maximum errors tip co-ordinates (vs non-linear)")
    a1.legend(fontsize=6, loc="center right", ncol=3)
    if failed:
        ns = sorted({int(r["modes"]) for r in failed if r["method"] == "ami-mam"})
        a1.text(0.98, 0.98, "MAM diverged (fmi2Discard) at n = " + ",".join(map(str, ns)), transform=a1.transAxes,
                ha="right", va="top", fontsize=7)
    for data, kind, alpha in [(rows, "exact Mee/u0 (FMU default)", 0.35), (rows_tab, "tabulated Mee/u0", 1.0)]:
        for method, style, color in [("ami-mdm", "o-", "C0"), ("ami-mam", "s--", "C3")]:
            sel = [r for r in data if r["method"] == method and not r["failed_at_s"]]
            a2.semilogy([int(r["modes"]) for r in sel], [float(r["cpu_step_s"]) for r in sel], style, color=color,
                        alpha=alpha, label=f"AMI {method[4:].upper()}, {kind}", ms=4)
        p_, n_ = (next(r for r in data if r["method"] == m) for m in ("perturbation", "nonlinear"))
        a2.semilogy([0], [float(p_["cpu_step_s"])], "*", ms=12, color="C4", alpha=alpha, label=f"PM, {kind}")
        a2.semilogy([nmax + 1], [float(n_["cpu_step_s"])], "^", ms=10, color="0.3", alpha=alpha, label=f"NL, {kind}")
    a2.set_xticks([0] + list(range(2, nmax + 1, 2)) + [nmax + 1],
                  ["PM"] + [str(k) for k in range(2, nmax + 1, 2)] + ["NL"])
    a2.set(xlabel="number of modes", ylabel="CPU time of the closed loop [s]",
           title=f"CPU time ({round(2.0 / h)} time steps)")
    a2.legend(fontsize=6, loc="center right")
    for a in (a1, a2):
        a.grid(True, which="both", alpha=0.3)
    fig.suptitle(f"arm3d ({variant}): errors and CPU time vs number of modes, closed loop")
    fig.tight_layout()
    fig.savefig(os.path.join(out, f"slide{number}.png"), dpi=110)
    plt.close(fig)
    say(f"slides {number} ({variant}): PM vs NL max tip error [{tip_err(pm)}] mm")
    for r in rows:
        if r["method"].startswith("ami") and (int(r["modes"]) in (1, 2, 3, 4, 6, 8, 12) or int(r["modes"]) == nmax):
            say(f"  {r['method']} n = {r['modes']}: " + (
                f"diverged at t = {float(r['failed_at_s']):g} s" if r["failed_at_s"] else
                f"max tip error [{tip_err(r)}] mm, "
                f"CPU {float(r['cpu_step_s']):.3f} s"))
    for data, kind in [(rows, "exact Mee/u0, the FMU default"), (rows_tab, "tabulated Mee/u0")]:
        cpu_ratios(data, kind)


def cpu_ratios(rows, kind):
    pm = next(r for r in rows if r["method"] == "perturbation")
    nl = next(r for r in rows if r["method"] == "nonlinear")
    mdm4 = next(r for r in rows if r["method"] == "ami-mdm" and r["modes"] == "4")
    say(f"  ({kind}) CPU time of the closed loop: AMI-4 (MDM) : perturbation : nonlinear = 1 : "
        f"{float(pm['cpu_step_s']) / float(mdm4['cpu_step_s']):.2f} : {float(nl['cpu_step_s']) / float(mdm4['cpu_step_s']):.1f} "
        f"({float(mdm4['cpu_step_s']):.3f} s, {float(pm['cpu_step_s']):.3f} s, {float(nl['cpu_step_s']):.3f} s)")


# ---------------------------------------------------------------- convergence
def convergence(out):
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for variant in ["soft", "stiff"]:
            omega_b, h = closed_loop.VARIANTS[variant]
            text = open(SCENES[variant]).read()
            cases = [(f"elements {n}", n, h / 4) for n in (1, 2, 4, 8)]
            cases += [(f"maxStep h/{k}", 2, h / k) for k in (2, 8, 16)]
            for label, n, ms in cases:
                scene = os.path.join(d, f"{variant}_{n}.toml")
                with open(scene, "w") as f:
                    f.write(re.sub(r"(?m)^elements = \d+", f"elements = {n}", text))
                csvp = os.path.join(d, "c.csv")
                grid = ["--grid", str(closed_loop.GRID[variant])] if closed_loop.GRID[variant] else []
                cargo("run", "--quiet", "--release", "--example", "arm3d_chart", "--", scene, "--omega-b", str(omega_b),
                      "--step", str(h), "--max-step", str(ms), "--no-ami", "--out", csvp, *grid)
                got = {r["method"]: r for r in read_csv(csvp)}
                nl, pm = got["nonlinear"], got["perturbation"]
                row = [variant, n, ms] + [float(nl[f"max_d{c}_m"]) for c in "xyz"] + \
                      [float(pm[f"max_d{c}_m"]) for c in "xyz"] + [float(nl["cpu_step_s"]), nl["failed_at_s"]]
                rows.append(row)
                say(f"convergence {variant} {label}: NL max |tip dx, dy, dz| "
                    f"[{', '.join(f'{1e3 * x:.4f}' for x in row[3:6])}] mm (PM [{', '.join(f'{1e3 * x:.4f}' for x in row[6:9])}]), "
                    f"NL CPU {row[9]:.2f} s" + (f", FAILED at {row[10]} s" if row[10] else ""))
    write_rows(os.path.join(out, "convergence.csv"),
               ["variant", "elements_per_link", "max_step_s", "nl_max_dx_m", "nl_max_dy_m", "nl_max_dz_m",
                "pm_max_dx_m", "pm_max_dy_m", "pm_max_dz_m", "nl_cpu_s", "failed_at_s"], rows)
    plot_convergence(out)


def plot_convergence(out):
    """convergence.png from convergence.csv (runs that diverged are left out and named)."""
    rows = read_csv(os.path.join(out, "convergence.csv"))
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, variant in zip(axes, ["soft", "stiff"]):
        h = closed_loop.VARIANTS[variant][1]
        sel = [r for r in rows if r["variant"] == variant and abs(float(r["max_step_s"]) - h / 4) < 1e-9 * h]
        ok = [r for r in sel if not r["failed_at_s"]]
        for c, coord in enumerate("xyz"):
            n = [int(r["elements_per_link"]) for r in ok]
            ax.plot(n, [1e3 * float(r[f"nl_max_d{coord}_m"]) for r in ok], "o-", color=f"C{c}", label=f"NL max |δ{coord}tip|")
            ax.plot(n, [1e3 * float(r[f"pm_max_d{coord}_m"]) for r in ok], "x:", color=f"C{c}", label=f"PM max |δ{coord}tip|")
        bad = [r for r in sel if r["failed_at_s"]]
        if bad:
            ax.text(0.02, 0.5, "\n".join(f"{r['elements_per_link']} element(s) per link: the loop diverged at "
                                          f"{float(r['failed_at_s']):g} s" for r in bad),
                    transform=ax.transAxes, fontsize=7)
        ax.set_xscale("log", base=2)
        ax.set(xlabel="elements per link", ylabel="max tip deviation [mm]", title=f"arm3d ({variant}), maxStep h/4")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    fig.suptitle("arm3d: closed-loop tip deviation vs elements per link")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "convergence.png"), dpi=110)
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default=os.path.join(HERE, "figures"))
    p.add_argument("--skip-convergence", action="store_true")
    a = p.parse_args(argv)
    os.makedirs(a.out, exist_ok=True)
    fmus = {}
    os.makedirs(os.path.join(ROOT, "target", "fmu"), exist_ok=True)
    cargo("build", "--quiet", "--release", "--bin", "flexplant", "--example", "arm3d_chart")
    for variant, scene in SCENES.items():
        fmus[variant] = build_fmu(scene, os.path.join(ROOT, "target", "fmu", f"arm3d_{variant}.fmu"))
    slide15(fmus["soft"], a.out)
    for variant, (n20, n21) in {"soft": (20, 21), "stiff": (22, 23)}.items():
        slide18(variant, fmus[variant], a.out)
        slide20(variant, fmus[variant], a.out, n20)
        chart(variant, a.out, n21)
    if not a.skip_convergence:
        convergence(a.out)
    with open(os.path.join(a.out, "summary.txt"), "w") as f:
        f.write("\n".join(LOG) + "\n")
    print(f"figures: wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
