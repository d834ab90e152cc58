#!/usr/bin/env python3
"""Benchmark (not a test): the nonlinear spin-up beam in flexplant and in Exudyn.

usage: bench_exudyn.py [--elements 4,8,16] [--steps 0.01,0.005] [--t-end 30]
                       [--masses consistent,cubic] [--exudyn-tol 1e-6]
                       [--ref-elements 32] [--ref-step 0.0025] [--repeats 3]

The case is examples/one_link (Kane, Ryan & Banerjee; ../shared/reference:
L = 10 m, EA = 2.8e7 N, EI = 1.4e4 N m², ρA = 1.2 kg/m, ρI = 6e-4 kg m, hub
angle prescribed by the spin-up profile, Ω = 6 rad/s after T = 15 s).
flexplant runs `flexplant simulate --fidelity nonlinear` (its own planar
SPACAR-style beams with each mass model of --masses, generalised-α with the
scene's ρ∞);
Exudyn runs ObjectBeamGeometricallyExact2D elements on NodeRigidBody2D nodes,
the hub node held by coordinate constraints with the rotation prescribed by an
offset user function, generalised-α with the same ρ∞ and step.

Both are measured as CPU time of the solve (Exudyn: process time around
SolveDynamic; flexplant: the child process's CPU time, so its start-up and
CSV writing count against it), and both give the transverse tip deflection in
the hub frame v = −sin e·x_tip + cos e·y_tip. Printed:
- at equal elements and step: CPU time of each (median of --repeats runs,
  interleaved) and the ratio Exudyn/flexplant;
- accuracy of each run: max |v| and its time, and the RMS difference of v(t)
  against an Exudyn reference run (--ref-elements, --ref-step);
- at equal accuracy (max |v| within 1 mm of 0.5737 m and RMS ≤ 2 mm): the
  cheapest run of each code that meets it, and the ratio of their CPU times.

Needs exudyn: `python3 -m venv target/venv-bench && target/venv-bench/bin/pip
install exudyn==1.13.6 numpy` (not part of the test venv), and a release build
(`cargo build --release --bin flexplant`).
"""
import argparse
import csv
import math
import os
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
SCENE = os.path.join(ROOT, "examples", "one_link", "scene.toml")
FLEXPLANT = os.path.join(ROOT, "target", "release", "flexplant")

# The case (examples/one_link/scene.toml and ../shared/reference/README.md)
L, EA, EI, RHO_A, RHO_I = 10.0, 2.8e7, 1.4e4, 1.2, 6e-4
OMEGA, T_RAMP = 6.0, 15.0
RHO_INF = 0.9
V_REF, V_TOL, RMS_TOL = 0.5737, 1e-3, 2e-3


def hub_angle(t):
    """Spin-up e(t) [rad]."""
    if t <= 0.0:
        return 0.0
    if t <= T_RAMP:
        return OMEGA / T_RAMP * (t * t / 2.0 + (T_RAMP / (2 * math.pi)) ** 2 * (math.cos(2 * math.pi * t / T_RAMP) - 1.0))
    return OMEGA * (t - T_RAMP / 2.0)


def run_exudyn(n, h, t_end, tol):
    """(times, v, cpu [s]) of an Exudyn spin-up with n elements and step h."""
    import exudyn as exu
    from exudyn.itemInterface import (
        CoordinateConstraint, MarkerNodeCoordinate, NodePointGround, NodeRigidBody2D,
        ObjectBeamGeometricallyExact2D, ObjectGround,
    )

    sc = exu.SystemContainer()
    mbs = sc.AddSystem()
    nodes = [mbs.AddNode(NodeRigidBody2D(referenceCoordinates=[L * i / n, 0.0, 0.0])) for i in range(n + 1)]
    for i in range(n):
        mbs.AddObject(ObjectBeamGeometricallyExact2D(
            nodeNumbers=[nodes[i], nodes[i + 1]], length=L / n, massPerLength=RHO_A,
            crossSectionInertia=RHO_I, bendingStiffness=EI, axialStiffness=EA,
            shearStiffness=1e3 * EA,  # shear-rigid (Euler–Bernoulli like flexplant's beams)
        ))
    mbs.AddObject(ObjectGround())
    ground = mbs.AddNode(NodePointGround())
    mg = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=ground, coordinate=0))
    for c in range(3):
        m = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=nodes[0], coordinate=c))
        if c < 2:
            mbs.AddObject(CoordinateConstraint(markerNumbers=[mg, m]))
        else:
            mbs.AddObject(CoordinateConstraint(
                markerNumbers=[mg, m], offsetUserFunction=lambda mbs, t, itemNumber, lOffset: hub_angle(t)))
    tip, hub = nodes[-1], nodes[0]
    rows = []

    def record(mbs, t):
        x, y = mbs.GetNodeOutput(tip, exu.OutputVariableType.Position)[:2]
        e = mbs.GetNodeOutput(hub, exu.OutputVariableType.Rotation)[2]
        rows.append((t, -math.sin(e) * x + math.cos(e) * y))
        return True

    mbs.SetPreStepUserFunction(record)
    mbs.Assemble()
    s = exu.SimulationSettings()
    s.timeIntegration.endTime = t_end
    s.timeIntegration.numberOfSteps = int(round(t_end / h))
    s.timeIntegration.generalizedAlpha.spectralRadius = RHO_INF
    s.timeIntegration.newton.relativeTolerance = tol
    s.timeIntegration.newton.absoluteTolerance = tol
    s.timeIntegration.verboseMode = 0
    s.solution.file.write = False
    s.show.computationTime = False
    s.show.statistics = False
    c0 = time.process_time()
    ok = exu.SolveDynamic(mbs, s)
    cpu = time.process_time() - c0
    if not ok:
        raise RuntimeError(f"Exudyn failed: {n} elements, step {h}")
    t, v = np.array(rows).T
    return t, v, cpu


def run_flexplant(n, h, t_end, mass):
    """(times, v, cpu [s]) of `flexplant simulate` with n elements, step h and a mass model."""
    with tempfile.TemporaryDirectory() as d:
        out = os.path.join(d, "run.csv")
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        subprocess.run([FLEXPLANT, "simulate", SCENE, "--fidelity", "nonlinear", "--elements", str(n),
                        "--step", repr(h), "--t-end", repr(t_end), "--mass", mass, "--quiet", "--out", out],
                       check=True)
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        with open(out, newline="") as f:
            rd = csv.reader(f)
            head = [h.split(" [")[0] for h in next(rd)]  # `tip.v [m]` -> `tip.v`
            data = np.array([[float(x) for x in row] for row in rd])
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return data[:, head.index("time")], data[:, head.index("tip.v")], cpu


def accuracy(t, v, ref_t, ref_v):
    i = int(np.argmax(np.abs(v)))
    rms = float(np.sqrt(np.mean((v - np.interp(t, ref_t, ref_v)) ** 2)))
    return abs(v[i]), t[i], rms


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--elements", default="4,8,16")
    p.add_argument("--steps", default="0.01,0.005")
    p.add_argument("--t-end", type=float, default=30.0)
    p.add_argument("--masses", default="consistent,cubic", help="flexplant beam mass models to run")
    p.add_argument("--exudyn-tol", type=float, default=1e-6, help="Exudyn Newton tolerance (its default 1e-10 is ~25x slower, same result)")
    p.add_argument("--ref-elements", type=int, default=32)
    p.add_argument("--ref-step", type=float, default=0.0025)
    p.add_argument("--repeats", type=int, default=3,
                   help="runs per code and case, interleaved (Exudyn, each flexplant mass, Exudyn, ...); the median CPU time is reported")
    a = p.parse_args(argv)
    if not os.path.exists(FLEXPLANT):
        print(f"bench_exudyn: build first: cargo build --release --bin flexplant ({FLEXPLANT} missing)", file=sys.stderr)
        return 2
    els = [int(x) for x in a.elements.split(",")]
    steps = [float(x) for x in a.steps.split(",")]
    print(f"reference: Exudyn, {a.ref_elements} elements, step {a.ref_step} s ...", flush=True)
    ref_t, ref_v, ref_cpu = run_exudyn(a.ref_elements, a.ref_step, a.t_end, a.exudyn_tol)
    vmax_ref = np.max(np.abs(ref_v))
    print(f"  max |v| = {vmax_ref:.4f} m ({ref_cpu:.2f} s CPU)")
    masses = a.masses.split(",")
    print(f"\n{'elements':>8} {'step [s]':>9} | {'code':>21} {'CPU [s]':>8} {'max|v| [m]':>10} {'RMS [mm]':>8} | Exudyn/this")
    runs = {"exudyn": []}
    for n in els:
        for h in steps:
            # interleaved repeats: a drift of the machine's speed moves
            # both codes alike; the results are deterministic (accuracy of
            # the first run), the CPU time is the median
            cpu = {"exudyn": []}
            acc = {}
            for k in range(max(1, a.repeats)):
                et, ev, ec = run_exudyn(n, h, a.t_end, a.exudyn_tol)
                cpu["exudyn"].append(ec)
                if k == 0:
                    acc["exudyn"] = accuracy(et, ev, ref_t, ref_v)
                for mass in masses:
                    code = f"flexplant ({mass})"
                    ft, fv, fc = run_flexplant(n, h, a.t_end, mass)
                    cpu.setdefault(code, []).append(fc)
                    if k == 0:
                        acc[code] = accuracy(ft, fv, ref_t, ref_v)
            rows = []
            for code, cs in cpu.items():
                c = float(np.median(cs))
                runs.setdefault(code, []).append((c, n, h, acc[code]))
                rows.append((code, c, acc[code]))
            ec = rows[0][1]
            for code, c, acc in rows:
                print(f"{n:>8} {h:>9g} | {code:>21} {c:>8.3f} {acc[0]:>10.4f} {1e3 * acc[2]:>8.2f} | {ec / c:>6.2f}x",
                      flush=True)
    print(f"\nequal accuracy (max |v| within {1e3 * V_TOL:g} mm of {V_REF} m and RMS <= {1e3 * RMS_TOL:g} mm vs the reference):")
    best = {}
    for code, rs in runs.items():
        ok = [r for r in rs if abs(r[3][0] - V_REF) <= V_TOL and r[3][2] <= RMS_TOL]
        if ok:
            best[code] = min(ok)
            c, n, h, _ = best[code]
            print(f"  {code:>21}: cheapest {n} elements, step {h:g} s: {c:.3f} s CPU")
        else:
            print(f"  {code:>21}: no run of the grid meets it")
    for code, b in best.items():
        if code != "exudyn" and "exudyn" in best:
            print(f"  Exudyn/{code} at equal accuracy: {best['exudyn'][0] / b[0]:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
