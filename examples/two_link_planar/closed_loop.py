#!/usr/bin/env python3
"""Closed loop around the two_link_planar FMU: decoupled PID on both joints.

usage: closed_loop.py FMU [--fidelity nonlinear|perturbation|ami] [--modes N]
                          [--step H] [--t-end T] [--omega-b W] [--zeta Z] [--csv OUT]

Build the FMU with
    cargo run --release -p fmu-build -- examples/two_link_planar/scene.toml -o two_link_planar.fmu

The FMU applies the nominal rigid-link feedforward u0(t) itself; its inputs
du[i] [N m] are the torque perturbations, its outputs de[i] = e − e0(t) [rad]
the joint deviations and tip.dx, tip.dy [m] the tip deviations from the
nominal rigid tip. The controller (method.md §7.2, slides 15–17) is

    δu = −M̄ee0(t) H(s) δe,   H(s) = Kp + Ki/s + Kd s on each joint,
    Kp = ω_b², Kd = 2 ζ ω_b, Ki = Kp ω_b / 10  (unit-inertia gains),

with ω_b = 12 rad/s and ζ = 0.8 by default. M̄ee0(t), the nominal joint-space
mass matrix, is read from the FMU outputs Mee[i,j] [kg m²] when it has them;
otherwise it is computed from the rigid-link model of resources/scene.toml
(rigid_two_link.py). If the FMU's Kp[i] parameter (a proportional action
inside the plant, slide 17) is nonzero, the controller omits its own
proportional term on that joint.

Discrete form at the communication step h (default 1 ms; δu is held over a
step): integral by the rectangle rule, derivative by the backward difference
of δe. The same script, unchanged, drives every fidelity: only the start value
of the `fidelity` parameter (and `modes` for ami) differs.

Prints a summary (max |δe|, max tip deviation, final values, wall time of the
loop) and optionally writes a CSV with columns t, de[i], du[i], tip.dx, tip.dy.
"""
import argparse
import os
import shutil
import sys
import time
import zipfile
from ctypes import byref

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    calloc,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    free,
)

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from rigid_two_link import RigidTwoLink  # noqa: E402


class FidelityUnavailable(ValueError):
    """The FMU's Fidelity enumeration lacks the requested item."""


def gains(omega_b=12.0, zeta=0.8):
    """Unit-inertia PID gains (Kp [s⁻²], Ki [s⁻³], Kd [s⁻¹]) for bandwidth ω_b [rad/s]."""
    kp = omega_b * omega_b
    return kp, kp * omega_b / 10.0, 2.0 * zeta * omega_b


def fidelity_item(md, name):
    """1-based item of `name` in the FMU's Fidelity enumeration."""
    for t in md.typeDefinitions:
        if t.name == "Fidelity":
            names = [i.name for i in t.items]
            if name in names:
                return names.index(name) + 1
            raise FidelityUnavailable(f"fidelity `{name}` is not offered by this FMU (items: {', '.join(names)})")
    raise FidelityUnavailable("the FMU has no Fidelity enumeration")


# fmpy's native logger proxy (fmpy.logging.addLoggerProxy: it formats the
# variadic message and calls the Python logger) keeps ONE process-wide pointer
# to the last Python logger registered with it. A logger that is garbage
# collected while that pointer still refers to it crashes the process at the
# next message of any FMU (fmpy's default callbacks go through the same
# proxy). So there is one logger for the whole process, never freed, and it
# routes each message by the callbacks' componentEnvironment to the list of
# the run that registered it (messages of other FMUs are printed as fmpy does).
_ROUTES = {}
_NEXT_KEY = [1]


def _route(env, name, status, category, message):
    text = message.decode(errors="replace") if message else ""
    sink = _ROUTES.get(env or 0)
    if sink is None:
        label = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"][status] if 0 <= status < 6 else status
        print(f"[{label}] {text}")
    else:
        sink.append((status, category.decode() if category else "", text))


_LOGGER = fmi2CallbackLoggerTYPE(_route)


def callbacks(messages):
    """fmi2CallbackFunctions whose logger appends (status, category, message) to `messages`
    (until release(cb))."""
    key = _NEXT_KEY[0]
    _NEXT_KEY[0] += 1
    _ROUTES[key] = messages
    cb = fmi2CallbackFunctions()
    cb.logger = _LOGGER
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    cb.componentEnvironment = key
    try:
        from fmpy.logging import addLoggerProxy

        addLoggerProxy(byref(cb))
    except Exception:
        pass
    return cb


def release(cb):
    """Stop routing the messages of `cb` (after fmi2FreeInstance)."""
    _ROUTES.pop(cb.componentEnvironment or 0, None)


def run(fmu_path, fidelity="perturbation", modes=None, h=1e-3, t_end=None, omega_b=12.0, zeta=0.8,
        stop_on_failure=False):
    """Run the closed loop; return a dict with the time series and summary figures.

    h [s] communication step, t_end [s] (default: the FMU's default experiment),
    omega_b [rad/s] bandwidth, zeta damping ratio. A failing fmi2DoStep
    (fmi2Discard: e.g. a diverging loop) raises FMICallException, unless
    stop_on_failure: then the run ends there and the result's `failure` is
    (t [s] of the failed step, the FMU's last message); else `failure` is None.
    """
    md = read_model_description(fmu_path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    start = {v.name: v.start for v in md.modelVariables}
    n = sum(1 for v in vr if v.startswith("du["))
    if t_end is None:
        t_end = float(md.defaultExperiment.stopTime)
    item = fidelity_item(md, fidelity)
    if modes is not None and "modes" not in vr:
        raise FidelityUnavailable("the FMU has no `modes` parameter")
    kp, ki, kd = gains(omega_b, zeta)
    # Proportional action inside the plant (slide 17): omit it here.
    kp_plant = [float(start.get(f"Kp[{i + 1}]") or 0.0) for i in range(n)]
    kp_joint = [0.0 if kp_plant[i] != 0.0 else kp for i in range(n)]
    has_mee = all(f"Mee[{i + 1},{j + 1}]" in vr for i in range(n) for j in range(n))
    mee_vr = [vr[f"Mee[{i + 1},{j + 1}]"] for i in range(n) for j in range(n)] if has_mee else None
    unzipdir = extract(fmu_path)
    rigid = None if has_mee else RigidTwoLink(os.path.join(unzipdir, "resources", "scene.toml"))
    de_vr = [vr[f"de[{i + 1}]"] for i in range(n)]
    du_vr = [vr[f"du[{i + 1}]"] for i in range(n)]
    tip_vr = [vr["tip.dx"], vr["tip.dy"]]
    fmu = FMU2Slave(
        guid=md.guid,
        unzipDirectory=unzipdir,
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="two_link_closed_loop",
    )
    messages = []
    cb = callbacks(messages)
    failure = None
    try:
        fmu.instantiate(callbacks=cb)
        fmu.setupExperiment(startTime=0.0, stopTime=t_end)
        fmu.enterInitializationMode()
        fmu.setInteger([vr["fidelity"]], [item])
        if modes is not None:
            fmu.setInteger([vr["modes"]], [int(modes)])
        fmu.exitInitializationMode()
        steps = int(round(t_end / h))
        integral = [0.0] * n
        prev = [0.0] * n
        rows = []
        wall0 = time.perf_counter()
        for k in range(steps + 1):
            t = k * h
            de = fmu.getReal(de_vr)
            tip = fmu.getReal(tip_vr)
            if has_mee:
                m = fmu.getReal(mee_vr)
                mee = [m[i * n:(i + 1) * n] for i in range(n)]
            else:
                mee = rigid.mee(t)
            v = []
            for i in range(n):
                integral[i] += de[i] * h
                d = 0.0 if k == 0 else (de[i] - prev[i]) / h
                v.append(kp_joint[i] * de[i] + ki * integral[i] + kd * d)
            du = [-sum(mee[i][j] * v[j] for j in range(n)) for i in range(n)]
            prev = list(de)
            rows.append((t, list(de), du if k < steps else [0.0] * n, list(tip)))
            if k == steps:
                break
            fmu.setReal(du_vr, du)
            try:
                fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
            except FMICallException as e:
                if not stop_on_failure:
                    raise
                reason = messages[-1][2] if messages else str(e)
                failure = (t, reason)
                rows[-1] = (t, list(de), [0.0] * n, list(tip))
                break
        wall = time.perf_counter() - wall0
        if failure is None:
            fmu.terminate()
    finally:
        fmu.freeInstance()
        release(cb)
        shutil.rmtree(unzipdir, ignore_errors=True)
    max_de = max(abs(x) for r in rows for x in r[1])
    max_tip = max(abs(x) for r in rows for x in r[3])
    return dict(
        t=[r[0] for r in rows],
        de=[r[1] for r in rows],
        du=[r[2] for r in rows],
        tip=[r[3] for r in rows],
        max_de=max_de,
        max_tip=max_tip,
        final_de=rows[-1][1],
        final_tip=rows[-1][3],
        steps=steps,
        wall_time=wall,
        fidelity=fidelity,
        modes=modes,
        mee_source="FMU outputs Mee[i,j]" if has_mee else "rigid_two_link.py (FMU has no Mee outputs)",
        gains=(kp, ki, kd),
        failure=failure,
    )


def write_csv(r, path):
    n = len(r["de"][0])
    with open(path, "w") as f:
        cols = ["t"] + [f"de[{i + 1}]" for i in range(n)] + [f"du[{i + 1}]" for i in range(n)] + ["tip.dx", "tip.dy"]
        f.write(",".join(cols) + "\n")
        for t, de, du, tip in zip(r["t"], r["de"], r["du"], r["tip"]):
            f.write(",".join(repr(x) for x in [t, *de, *du, *tip]) + "\n")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("fmu")
    p.add_argument("--fidelity", default="perturbation", choices=["nonlinear", "perturbation", "ami"])
    p.add_argument("--modes", type=int, default=None, help="number of modes (fidelity ami)")
    p.add_argument("--step", type=float, default=1e-3, help="communication step [s]")
    p.add_argument("--t-end", type=float, default=None, help="end time [s] (default: the FMU's)")
    p.add_argument("--omega-b", type=float, default=12.0, help="PID bandwidth [rad/s]")
    p.add_argument("--zeta", type=float, default=0.8, help="PID damping ratio")
    p.add_argument("--csv", default=None, help="write the time series to this CSV file")
    a = p.parse_args(argv)
    if not zipfile.is_zipfile(a.fmu):
        p.error(f"{a.fmu} is not an FMU (zip) file")
    try:
        r = run(a.fmu, a.fidelity, a.modes, a.step, a.t_end, a.omega_b, a.zeta)
    except FidelityUnavailable as e:
        print(f"closed_loop: {e}", file=sys.stderr)
        return 2
    if a.csv:
        write_csv(r, a.csv)
    kp, ki, kd = r["gains"]
    fd = ", ".join(f"{1e3 * x:.3f}" for x in r["final_de"])
    ft = ", ".join(f"{1e3 * x:.3f}" for x in r["final_tip"])
    label = r["fidelity"] + (f" ({r['modes']} modes)" if r["modes"] else "")
    print(f"two_link closed loop, fidelity {label}: Kp {kp:g}, Ki {ki:g}, Kd {kd:g}; M̄ee0 from {r['mee_source']}")
    print(f"  max |de| = {1e3 * r['max_de']:.3f} mrad, max |tip deviation| = {1e3 * r['max_tip']:.3f} mm")
    print(f"  final de = [{fd}] mrad, final tip deviation = [{ft}] mm at t = {r['t'][-1]:g} s")
    print(f"  {r['steps']} steps, loop wall time {r['wall_time']:.2f} s ({1e6 * r['wall_time'] / r['steps']:.0f} us/step)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
