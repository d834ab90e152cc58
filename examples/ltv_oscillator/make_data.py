#!/usr/bin/env python3
"""Write oscillator.npz: a 2-DOF oscillator with time-varying coupling stiffness.

    ground --k1,c1-- mass 1 --k2(t),c2-- mass 2
    k2(t) = k (1 + 0.5 sin(0.5 t))      [N/m]

One input u[1]: a force [N] on mass 1. Outputs y[1], y[2]: the two positions [m].
The matrices are tabulated on t = 0 .. 20 s every 0.05 s (401 points).
numpy only; usage: python3 make_data.py [OUT.npz]   (default: next to this script)
"""
import os
import sys

import numpy as np

m1, m2 = 1.0, 0.5  # [kg]
k1, k = 100.0, 50.0  # [N/m]
c1, c2 = 1.5, 0.5  # [N s/m]  light damping (modal damping ratios about 3-5 %)
T_END, DT = 20.0, 0.05  # [s]


def arrays():
    t = np.linspace(0.0, T_END, int(round(T_END / DT)) + 1)
    k2 = k * (1.0 + 0.5 * np.sin(0.5 * t))
    K = np.zeros((t.size, 2, 2))
    K[:, 0, 0] = k1 + k2
    K[:, 0, 1] = -k2
    K[:, 1, 0] = -k2
    K[:, 1, 1] = k2
    M = np.diag([m1, m2])
    C = np.array([[c1 + c2, -c2], [-c2, c2]])
    B = np.array([[1.0], [0.0]])
    Cy = np.eye(2)
    return dict(t=t, M=M, C=C, K=K, B=B, Cy=Cy)


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    out = sys.argv[1] if len(sys.argv) > 1 else os.path.join(here, "oscillator.npz")
    np.savez_compressed(out, **arrays())
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
