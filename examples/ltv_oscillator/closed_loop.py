#!/usr/bin/env python3
"""Closed loop around the ltv_oscillator FMU: a Python PI controller on y[1].

usage: python3 closed_loop.py PATH/TO/ltv_oscillator.fmu

The FMU is built with `cargo run --release -p fmu-build -- examples/ltv_oscillator/scene.toml -o OUT.fmu`.
The controller drives the force u[1] [N] on mass 1 so that its position y[1] [m]
tracks a step setpoint; it is sampled at the communication step h (the FMU holds
u constant over the step). Prints a one-line summary: final error, overshoot,
number of steps and wall time of the loop.
"""
import shutil
import sys
import time

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave


def run(fmu_path, setpoint=0.01, kp=20.0, ki=50.0, h=0.01, t_end=20.0):
    """Run the loop; return a dict with the trajectory and summary figures.

    setpoint [m], kp [N/m], ki [N/(m s)], h [s] communication step, t_end [s].
    """
    md = read_model_description(fmu_path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzipdir = extract(fmu_path)
    fmu = FMU2Slave(
        guid=md.guid,
        unzipDirectory=unzipdir,
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="closed_loop",
    )
    try:
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0, stopTime=t_end)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        integral = 0.0
        t = 0.0
        y = fmu.getReal([vr["y[1]"]])[0]
        ts, ys, us = [t], [y], [0.0]
        steps = int(round(t_end / h))
        start = time.perf_counter()
        for k in range(steps):
            e = setpoint - y
            integral += e * h
            u = kp * e + ki * integral
            fmu.setReal([vr["u[1]"]], [u])
            fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
            t = (k + 1) * h
            y = fmu.getReal([vr["y[1]"]])[0]
            ts.append(t)
            ys.append(y)
            us.append(u)
        wall = time.perf_counter() - start
        fmu.terminate()
    finally:
        fmu.freeInstance()
        shutil.rmtree(unzipdir, ignore_errors=True)
    overshoot = max(0.0, (max(ys) - setpoint) / setpoint)
    return dict(
        t=ts,
        y=ys,
        u=us,
        final_error=setpoint - ys[-1],
        overshoot=overshoot,
        steps=steps,
        wall_time=wall,
        setpoint=setpoint,
    )


def main():
    if len(sys.argv) != 2:
        print(__doc__)
        sys.exit(2)
    r = run(sys.argv[1])
    print(
        f"closed loop: setpoint {r['setpoint']} m, final error {r['final_error']:.3e} m, "
        f"overshoot {100 * r['overshoot']:.1f} %, {r['steps']} steps, "
        f"loop wall time {r['wall_time'] * 1e3:.1f} ms ({r['wall_time'] / r['steps'] * 1e6:.1f} us/step)"
    )


if __name__ == "__main__":
    main()
