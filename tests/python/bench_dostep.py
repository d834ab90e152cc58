#!/usr/bin/env python3
"""Benchmark (not a test): cost of fmi2DoStep seen from fmpy.

usage: target/venv/bin/python tests/python/bench_dostep.py PATH/TO/ltv_oscillator.fmu

Prints the median (over 7 batches) of microseconds per doStep for 1 internal
sub-step (h = maxStep = 1 ms) and 10 sub-steps (h = 10 ms), for a bare doStep
loop and for doStep + setReal(u) + getReal(y).
"""
import statistics
import sys
import time

from fmu_util import Slave


def per_step(fmu, h, n, io):
    s = Slave(fmu, start={"maxStep": 1e-3})
    try:
        vr_u, vr_y = [s.vr["u[1]"]], [s.vr["y[1]"], s.vr["y[2]"]]
        f = s.fmu
        t = 0.0
        t0 = time.perf_counter()
        for _ in range(n):
            if io:
                f.setReal(vr_u, [1.0])
            f.doStep(currentCommunicationPoint=t, communicationStepSize=h)
            if io:
                f.getReal(vr_y)
            t += h
        return (time.perf_counter() - t0) / n * 1e6
    finally:
        s.close()


def main():
    fmu = sys.argv[1]
    n = 5000
    rows = []
    for label, io in [("doStep", False), ("setReal+doStep+getReal", True)]:
        for sub, h in [(1, 1e-3), (10, 1e-2)]:
            us = statistics.median(per_step(fmu, h, n, io) for _ in range(7))
            rows.append((label, sub, us))
    base = {label: us for label, sub, us in rows if sub == 1}
    for label, sub, us in rows:
        print(f"{label:>24}: {sub:>2} sub-steps {us:8.2f} us per call (ratio {us / base[label]:.2f})")


if __name__ == "__main__":
    main()
