#!/usr/bin/env python3
"""The failure case of slide 19 on the two_link_planar FMU: a controller that the
frozen-time margins (`flexplant bode`) predict unstable, run in closed loop.

usage: instability.py FMU [--controller FILE.toml] [--fidelity F] [--modes N]
                          [--switch T] [--t-end T] [--max-step H] [--step H] [--csv OUT]

The controller files hold `[controller] kind = "pid" | "pid_pole"` with unit-inertia
gains (kp, ki, kd or omega_b, zeta), `pole` [rad/s] and `sample_time` [s]; the law
at communication step h (module doc of flexplant::freq, the same as closed_loop.py
plus the pole) is

    I_k = I_{k-1} + h de_k,  v_k = Kp de_k + Ki I_k + Kd (de_k - de_{k-1})/h,
    w_k = a w_{k-1} + (1 - a) v_k  (a = exp(-pole h); w = v without a pole),
    du_k = -Mee0(t_k) w_k,  held over [t_k, t_k + h].

Without --switch the controller runs from t = 0 (the arm moves under it). With
--switch T the stable controller (controller_pid.toml) runs until T (the motion
ends at 1 s; the arm then rests in its final configuration) and the given one
from T on. The loop stops at the first step the FMU refuses (fmi2Discard or
fmi2Error: a diverged plant) and reports the time.

growth_rate() fits ln(peak-to-peak of de[1] per window) against t: the growth
rate [1/s] of the dominant closed-loop mode, to compare with ln|z|/h of the
sampled closed loop (`flexplant bode --controller FILE`).
"""
import argparse
import math
import shutil
import sys
import tomllib

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave


class Controller:
    """The discrete decoupled PID (+ pole) of one controller file, for n joints."""

    def __init__(self, path, n, h):
        with open(path, "rb") as f:
            c = tomllib.load(f)["controller"]
        wb, zeta = c.get("omega_b"), c.get("zeta", 0.8)
        self.kp = c.get("kp", wb * wb if wb else None)
        self.ki = c.get("ki", wb ** 3 / 10.0 if wb else None)
        self.kd = c.get("kd", 2.0 * zeta * wb if wb else None)
        if c["kind"] not in ("pid", "pid_pole") or None in (self.kp, self.ki, self.kd):
            raise ValueError(f"{path}: expected kind pid or pid_pole with gains")
        self.a = math.exp(-c["pole"] * h) if c["kind"] == "pid_pole" else 0.0
        self.h = h
        self.name = c.get("name", c["kind"])
        self.integral = [0.0] * n
        self.prev = None
        self.w = [0.0] * n

    def update(self, de, mee):
        n, h = len(de), self.h
        prev = self.prev if self.prev is not None else de
        v = []
        for i in range(n):
            self.integral[i] += de[i] * h
            v.append(self.kp * de[i] + self.ki * self.integral[i] + self.kd * (de[i] - prev[i]) / h)
        self.w = [self.a * self.w[i] + (1.0 - self.a) * v[i] for i in range(n)]
        self.prev = list(de)
        return [-sum(mee[i][j] * self.w[j] for j in range(n)) for i in range(n)]


def fidelity_item(md, name):
    for t in md.typeDefinitions:
        if t.name == "Fidelity":
            return [i.name for i in t.items].index(name) + 1
    raise ValueError("the FMU has no Fidelity enumeration")


def run(fmu_path, controller, fidelity="perturbation", modes=None, switch=None, stable=None,
        h=1e-3, max_step=1e-4, t_end=2.0, kick=0.0):
    """Closed loop; returns dict(t, de, du, stopped (time or None), message)."""
    md = read_model_description(fmu_path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    n = sum(1 for v in vr if v.startswith("du["))
    de_vr = [vr[f"de[{i + 1}]"] for i in range(n)]
    du_vr = [vr[f"du[{i + 1}]"] for i in range(n)]
    mee_vr = [vr[f"Mee[{i + 1},{j + 1}]"] for i in range(n) for j in range(n)]
    unzipdir = extract(fmu_path)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir,
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="instability")
    first = Controller(stable if switch is not None else controller, n, h)
    rows, stopped, message = [], None, ""
    try:
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0, stopTime=t_end)
        fmu.enterInitializationMode()
        fmu.setInteger([vr["fidelity"]], [fidelity_item(md, fidelity)])
        if modes is not None:
            fmu.setInteger([vr["modes"]], [int(modes)])
        fmu.setReal([vr["maxStep"]], [max_step])
        fmu.exitInitializationMode()
        ctrl = first
        steps = int(round(t_end / h))
        for k in range(steps + 1):
            t = k * h
            if switch is not None and ctrl is first and t >= switch - 1e-12:
                ctrl = Controller(controller, n, h)
            de = fmu.getReal(de_vr)
            m = fmu.getReal(mee_vr)
            du = ctrl.update(de, [m[i * n:(i + 1) * n] for i in range(n)])
            if switch is not None and abs(t - switch) < 0.5 * h:
                du[0] += kick
            rows.append((t, list(de), du))
            if k == steps:
                break
            fmu.setReal(du_vr, du)
            try:
                fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
            except Exception as e:  # fmi2Discard / fmi2Error: the plant diverged
                stopped, message = t, str(e)
                break
        try:
            fmu.terminate()
        except Exception:
            pass
    finally:
        fmu.freeInstance()
        shutil.rmtree(unzipdir, ignore_errors=True)
    return dict(t=[r[0] for r in rows], de=[r[1] for r in rows], du=[r[2] for r in rows],
                stopped=stopped, message=message)


def growth_rate(t, x, t_from, window=25, lo=1e-5, hi=3e-2):
    """Least-squares slope of ln(RMS of x about its mean over `window` samples)
    against the window's mid time, over windows after t_from with lo < RMS < hi
    (the linear regime). Returns (rate [1/s], number of windows)."""
    pts = []
    for s in range(0, len(t) - window, window):
        if t[s] < t_from:
            continue
        seg = x[s:s + window]
        m = sum(seg) / window
        a = math.sqrt(sum((v - m) ** 2 for v in seg) / window)
        if lo < a < hi:
            pts.append((0.5 * (t[s] + t[s + window - 1]), math.log(a)))
    if len(pts) < 3:
        return float("nan"), len(pts)
    mt = sum(p[0] for p in pts) / len(pts)
    my = sum(p[1] for p in pts) / len(pts)
    sxx = sum((p[0] - mt) ** 2 for p in pts)
    sxy = sum((p[0] - mt) * (p[1] - my) for p in pts)
    return sxy / sxx, len(pts)


def main(argv=None):
    import os
    here = os.path.dirname(os.path.abspath(__file__))
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("fmu")
    p.add_argument("--controller", default=os.path.join(here, "controller_pid_pole.toml"))
    p.add_argument("--stable", default=os.path.join(here, "controller_pid.toml"))
    p.add_argument("--fidelity", default="perturbation", choices=["nonlinear", "perturbation", "ami"])
    p.add_argument("--modes", type=int, default=None)
    p.add_argument("--switch", type=float, default=None, help="switch from the stable controller at T [s]")
    p.add_argument("--kick", type=float, default=0.0, help="du[1] impulse at the switch [N m]")
    p.add_argument("--t-end", type=float, default=2.0)
    p.add_argument("--step", type=float, default=1e-3)
    p.add_argument("--max-step", type=float, default=1e-4)
    p.add_argument("--csv", default=None)
    a = p.parse_args(argv)
    r = run(a.fmu, a.controller, a.fidelity, a.modes, a.switch, a.stable, a.step, a.max_step,
            a.t_end, a.kick)
    de1 = [d[0] for d in r["de"]]
    rate, nw = growth_rate(r["t"], de1, (a.switch or 0.0) + 0.15)
    print(f"{a.fidelity}: max |de[1]| = {max(abs(x) for x in de1):.3e} rad; "
          f"growth rate {rate:.3f} 1/s ({nw} windows)"
          + (f"; the FMU stopped at t = {r['stopped']} s: {r['message']}" if r["stopped"] is not None else ""))
    if a.csv:
        with open(a.csv, "w") as f:
            f.write("t,de[1],de[2],du[1],du[2]\n")
            for t, de, du in zip(r["t"], r["de"], r["du"]):
                f.write(",".join(repr(x) for x in [t, *de, *du]) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
