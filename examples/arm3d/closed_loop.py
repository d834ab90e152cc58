#!/usr/bin/env python3
"""Closed loop around the spatial two-link arm FMU (issue 10, slides 15–23).

usage: closed_loop.py FMU [--variant soft|stiff] [--fidelity nonlinear|perturbation|ami]
                          [--modes N] [--mode-correction exc|mdm|mam] [--kp-in-plant | --no-kp-in-plant]
                          [--max-step S] [--t-end T] [--csv OUT] [--png OUT]

Build the FMUs with
    cargo run --release -p fmu-build -- examples/arm3d/scene.toml -o arm3d.fmu         (soft)
    cargo run --release -p fmu-build -- examples/arm3d/stiff.toml -o arm3d_stiff.fmu   (stiff)

u = u0(t) + δu: the FMU applies the rigid-link feedforward u0(t) (inverse
dynamics of the nominal straight-line motion, gravity included) itself; this
script closes the loop on its three joints (yaw, shoulder, elbow) with

    δu = −M̄ee0(t) H(s) δe,   H(s) = Kp + Ki/s + Kd s on each joint,
    Kp = ω_b², Kd = 1.6 ω_b, Ki = ω_b³/10   (unit-inertia gains),

sampled at the communication step h (δu held over the step), integral by the
rectangle rule including the current sample, derivative by the backward
difference (zero at the first sample), M̄ee0(t) [kg m²] from the FMU outputs
Mee[i,j]. Variants: soft (ω_b = 12 rad/s, h = 1 ms) and stiff (ω_b = 60 rad/s,
h = 0.5 ms, linearisation grid 1 ms instead of the scene's 5 ms: see GRID).
The loop is examples/fmi_loop.py, shared with the planar arm.

The FMU's internal step maxStep is set to h/4 (--max-step; also the FMU's
default, the scenes' [simulation] max_step): with one generalised-alpha step
per communication step (maxStep = h) the sampled derivative action excites
the integrator's sign-alternating spurious roots of the unresolved stiff
modes and the loop diverges within 0.05 s in every fidelity, whereas two or
more sub-steps per communication step are stable (README, "Why maxStep =
h/4"; examples/arm3d/discrete_map.py).

AMI (--fidelity ami, 4 modes and the FMU's default correction `exc` by
default: the truncated modes' static response to the tabulated σ0, the
gravity/inertia sag, added to the modal one; δu through the retained modes
only; `mam` adds that of δu too, integrated in the basis (the modes plus the
actuators' load-dependent Ritz vectors, no feed-through δu → δe), `mdm`
misses the sag): the proportional action goes inside the plant, Kp[i] = ω_b² M̄ee0,ii(0)
[N m/rad] (slide 17: the modal basis then holds the three closed-loop joint
modes), and the controller subtracts it from its unchanged law
(fmi_loop kp_split), so every fidelity sees the same total control law.
--no-kp-in-plant runs the AMI without it; --kp-in-plant puts it inside the
plant of any fidelity.

Prints a short summary; --csv writes time, de[1..3] [rad], du[1..3] [N m],
tip.dx, tip.dy, tip.dz [m]; --png draws slide 20 (δe_i and the tip
deviations) for nonlinear, perturbation and AMI with 4 modes (it runs the
other two fidelities too).
"""
import argparse
import os
import sys
import zipfile

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
import fmi_loop  # noqa: E402

VARIANTS = {
    # ω_b [rad/s], communication step h [s]
    "soft": (12.0, 1e-3),
    "stiff": (60.0, 5e-4),
}
# FMU `grid` [s] of the linearisation tables per variant (None: the scene's
# 5 ms). The rigid nominal tip position behind tip.dx, tip.dy is interpolated
# linearly between grid points, an error of about g² a / 8 (a: the nominal
# tip acceleration, up to 17.6 m/s²): 0.05 mm at 5 ms, a fifth of the stiff
# arm's peak tip deviation; 1 ms makes it 25 times smaller.
GRID = {"soft": None, "stiff": 1e-3}
ZETA = 0.8  # Kd = 2 ζ ω_b = 1.6 ω_b
CORRECTION = {"mdm": 1, "mam": 2, "exc": 3}


def mee_at_start(fmu_path, params=None):
    """M̄ee0(0) [kg m²] (3×3 rows) from the FMU outputs Mee[i,j] after initialisation
    with the start values `params` {name: value} (e.g. the payload `masses.tip.m`)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    import shutil

    md = read_model_description(fmu_path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    n = sum(1 for v in vr if v.startswith("du["))
    unzipdir = extract(fmu_path)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="arm3d_mee")
    messages = []
    cb = fmi_loop.callbacks(messages)
    try:
        fmu.instantiate(callbacks=cb)
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmi_loop.set_start(fmu, md, vr, params or {})
        fmu.exitInitializationMode()
        m = fmu.getReal([vr[f"Mee[{i + 1},{j + 1}]"] for i in range(n) for j in range(n)])
        fmu.terminate()
    finally:
        fmu.freeInstance()
        fmi_loop.release(cb)
        shutil.rmtree(unzipdir, ignore_errors=True)
    return [m[i * n:(i + 1) * n] for i in range(n)]


def plant_kp(fmu_path, omega_b, params=None):
    """Kp[i] = ω_b² M̄ee0,ii(0) [N m/rad]: the proportional action inside the plant
    (M̄ee0 of the FMU with the start values `params`)."""
    mee = mee_at_start(fmu_path, params)
    return [omega_b * omega_b * mee[i][i] for i in range(len(mee))]


def run(fmu_path, variant="soft", fidelity="perturbation", modes=None, correction="exc", kp_in_plant=None,
        max_step=None, t_end=None, stop_on_failure=False, params=None, omega_b=None, h=None):
    """One closed-loop run of `variant`; the result dict of fmi_loop.run plus
    `variant`, `max_step` [s], `kp_plant` [N m/rad] and `label`.

    omega_b [rad/s], h [s]: bandwidth and communication step instead of the
    variant's (examples/sweep); params: further start values, set before
    M̄ee0(0) is read for the plant's Kp (a payload `masses.tip.m` changes it).

    modes: AMI mode count (default 4); correction: AMI output mdm|mam|exc (default exc, the
    FMU's default: the static correction of the truncated modes for sigma0 only);
    kp_in_plant: proportional action inside the plant (default: for ami only),
    subtracted from the controller's law; max_step [s]: the FMU's maxStep
    (default h/4; "fmu": not set, the scene's [simulation] max_step)."""
    omega_b = VARIANTS[variant][0] if omega_b is None else omega_b
    h = VARIANTS[variant][1] if h is None else h
    if max_step is None:
        max_step = h / 4
    p = {} if max_step == "fmu" else {"maxStep": max_step}
    if GRID[variant]:
        p["grid"] = GRID[variant]
    if fidelity == "ami":
        if modes is None:
            modes = 4
        p["modeCorrection"] = CORRECTION[correction]
    if kp_in_plant is None:
        kp_in_plant = fidelity == "ami"
    p.update(params or {})
    if kp_in_plant:
        physics = {k: v for k, v in p.items() if not k.startswith("Kp[")}
        p.update({f"Kp[{i + 1}]": k for i, k in enumerate(plant_kp(fmu_path, omega_b, physics))})
        p.update({k: v for k, v in (params or {}).items() if k.startswith("Kp[")})
    r = fmi_loop.run(fmu_path, fidelity, modes, h, t_end, omega_b, ZETA, stop_on_failure=stop_on_failure,
                     params=p, instance_name=f"arm3d_{variant}", kp_split=True)
    r.update(variant=variant, max_step=max_step, label=label(fidelity, modes, correction if fidelity == "ami" else None))
    return r


def label(fidelity, modes=None, correction=None):
    if fidelity == "ami":
        return f"AMI, {modes} modes ({(correction or 'exc').upper()})"
    return {"nonlinear": "non-linear method", "perturbation": "perturbation method"}.get(fidelity, fidelity)


def write_csv(r, path, fmt=repr):
    fmi_loop.write_csv(r, path, time_column="time", fmt=fmt)


def plot_slide20(runs, title, path):
    """Slide 20/22: δe_i [mrad] and tip δx, δy, δz [mm] of several runs (two panels, legends inside)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 4.4))
    styles = ["-", "--", ":", "-."]
    for k, r in enumerate(runs):
        t = r["t"]
        for i in range(3):
            a1.plot(t, [1e3 * d[i] for d in r["de"]], styles[k % 4], color=f"C{i}",
                    label=f"δe{i + 1}, {r['label']}")
        for i, name in enumerate(r["tip_names"]):
            a2.plot(t, [1e3 * d[i] for d in r["tip"]], styles[k % 4], color=f"C{i + 3}",
                    label=f"δ{name[-1]}tip, {r['label']}")
    a1.set(xlabel="t [s]", ylabel="δe [mrad]", title="Actuator rotations")
    a2.set(xlabel="t [s]", ylabel="δxyz tip [mm]", title="Tip co-ordinates")
    for a in (a1, a2):
        a.grid(True, alpha=0.3)
        a.legend(fontsize=6, loc="best", ncol=2)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def summary(r):
    kp, ki, kd = r["gains"]
    d = [max(abs(x[i]) for x in r["de"]) for i in range(3)]
    tp = [max(abs(x[i]) for x in r["tip"]) for i in range(len(r["tip_names"]))]
    lines = [
        f"arm3d {r['variant']} closed loop, {r['label']}: Kp {kp:g}, Ki {ki:g}, Kd {kd:g}; M̄ee0 from {r['mee_source']}; "
        f"maxStep {r['max_step']:g} s" + (f"; Kp in plant {[round(k, 2) for k in r['kp_plant']]} N m/rad"
                                          if any(r["kp_plant"]) else ""),
        "  max |de_i| = [" + ", ".join(f"{1e3 * x:.4f}" for x in d) + "] mrad, max |tip dx, dy, dz| = ["
        + ", ".join(f"{1e3 * x:.4f}" for x in tp) + "] mm",
        "  final de = [" + ", ".join(f"{1e3 * x:.4f}" for x in r["final_de"]) + "] mrad, final tip deviation = ["
        + ", ".join(f"{1e3 * x:.4f}" for x in r["final_tip"]) + f"] mm at t = {r['t'][-1]:g} s",
        f"  {r['steps']} steps, loop CPU time {r['cpu_time']:.2f} s, wall {r['wall_time']:.2f} s",
    ]
    if r["failure"]:
        lines.append(f"  FAILED at t = {r['failure'][0]:g} s: {r['failure'][1]}")
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("fmu")
    p.add_argument("--variant", default="soft", choices=sorted(VARIANTS))
    p.add_argument("--fidelity", default="perturbation", choices=["nonlinear", "perturbation", "ami"])
    p.add_argument("--modes", type=int, default=None, help="number of modes (fidelity ami; default 4)")
    p.add_argument("--mode-correction", default="exc", choices=sorted(CORRECTION), help="AMI output (default exc)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--kp-in-plant", dest="kp_in_plant", action="store_true", default=None,
                   help="proportional action inside the plant (default: for ami only)")
    g.add_argument("--no-kp-in-plant", dest="kp_in_plant", action="store_false")
    p.add_argument("--max-step", type=float, default=None, help="FMU maxStep [s] (default h/4)")
    p.add_argument("--t-end", type=float, default=None, help="end time [s] (default: the FMU's, 2 s)")
    p.add_argument("--csv", default=None, help="write the time series to this CSV file")
    p.add_argument("--png", default=None, help="draw slide 20: nonlinear, perturbation and AMI-4 (runs all three)")
    a = p.parse_args(argv)
    if not zipfile.is_zipfile(a.fmu):
        p.error(f"{a.fmu} is not an FMU (zip) file")
    try:
        r = run(a.fmu, a.variant, a.fidelity, a.modes, a.mode_correction, a.kp_in_plant, a.max_step, a.t_end,
                stop_on_failure=True)
    except fmi_loop.FidelityUnavailable as e:
        print(f"closed_loop: {e}", file=sys.stderr)
        return 2
    print(summary(r))
    if a.csv:
        write_csv(r, a.csv)
    if a.png:
        runs = {r["fidelity"]: r}
        for fid in ["nonlinear", "perturbation", "ami"]:
            if fid not in runs:
                runs[fid] = run(a.fmu, a.variant, fid, None, a.mode_correction, None, a.max_step, a.t_end,
                                stop_on_failure=True)
                print(summary(runs[fid]))
        plot_slide20([runs[f] for f in ["nonlinear", "perturbation", "ami"]],
                     f"arm3d ({a.variant}): deviations from the nominal trajectory", a.png)
        print(f"closed_loop: wrote {a.png}")
    return 1 if r["failure"] else 0


if __name__ == "__main__":
    sys.exit(main())
