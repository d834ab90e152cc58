#!/usr/bin/env python3
"""The sampled PID loop around the frozen arm: the generalised-alpha step as
the FMU takes it against the exact zero-order hold (README, "Why maxStep = h/4").

usage: discrete_map.py LIN.npz T H OMEGA_B [--rho R,R,...] [--substeps N,N,...]
                       [--jump reaccelerate,keep,...]

LIN.npz: `flexplant linearize SCENE --out LIN.npz`; T [s] the frozen time
(the LTV view M, C, K interpolated linearly as the FMU does), H [s] the
communication step, OMEGA_B [rad/s] the PID bandwidth of closed_loop.py
(Kp = w², Kd = 1.6 w, Ki = w³/10, unit-inertia gains, du = -Mee0 v; integral
by the rectangle rule including the current sample, derivative by the
backward difference), as src/freq.rs's sampled closed loop.

Plant  M q'' + C q' + K q = Bu du,  de = Bu^T q.
Exact: x = [q; q'], [Phi Gam; 0 I] = expm([A Bc; 0 0] H).
Generalised alpha (src/integrator.rs, Arnold-Bruls form, rho_inf R): state
[q, q', q'', a]; at each sample du_k is computed from de_k, q'' re-solved
from the equation of motion, a treated by the input-jump rule, then N equal
sub-steps with du_k held. Jump rules: reaccelerate (the FMU's: a += dq''),
keep (a unchanged: first order in the sub-step for O(1) input jumps), reset
(a = q''), stale (no re-solve: first order), filtered (a += S^-1 M dq'',
S = M + g' C + b' K the step's matrix: dq'' for the resolved modes, second
order, about 1/(b' w²) of it for the unresolved ones: a candidate fix).

Prints the largest |z| of each closed-loop map (> 1: the loop diverges).
Independent of the Rust code: only numpy/scipy and the exported tables.
"""
import argparse

import numpy as np
import scipy.linalg as sl


def frozen(path, t):
    z = np.load(path)
    tg = z["t"]
    i = min(np.searchsorted(tg, t, side="right") - 1, len(tg) - 1)

    def at(name):
        a = z[name]
        if i >= len(tg) - 1 or t <= tg[0]:
            return a[max(i, 0)]
        w = (t - tg[i]) / (tg[i + 1] - tg[i])
        return a[i] + w * (a[i + 1] - a[i])

    return at("M"), at("C"), at("K"), at("Mee0"), z["Bu"]


def params(rho):
    am = (2 * rho - 1) / (rho + 1)
    af = rho / (rho + 1)
    return am, af, 0.25 * (1 - am + af) ** 2, 0.5 - am + af


class Loop:
    def __init__(self, plant, h, omega_b):
        self.M, self.C, self.K, self.Mee, self.Bu = plant
        self.h = h
        self.gains = (omega_b ** 2, omega_b ** 3 / 10, 1.6 * omega_b)
        self.Minv = np.linalg.inv(self.M)

    def control(self, q, integral, e_prev):
        kp, ki, kd = self.gains
        e = self.Bu.T @ q
        integral = integral + self.h * e
        v = kp * e + ki * integral + kd * (e - e_prev) / self.h
        return -self.Mee @ v, integral, e

    def exact(self):
        n, na = self.Bu.shape
        A = np.block([[np.zeros((n, n)), np.eye(n)], [-self.Minv @ self.K, -self.Minv @ self.C]])
        B = np.vstack([np.zeros((n, na)), self.Minv @ self.Bu])
        E = sl.expm(np.block([[A, B], [np.zeros((na, 2 * n + na))]]) * self.h)
        phi, gam = E[:2 * n, :2 * n], E[:2 * n, 2 * n:]

        def f(z):
            x, i, ep = z[:2 * n], z[2 * n:2 * n + na], z[2 * n + na:]
            u, i, e = self.control(x[:n], i, ep)
            return np.concatenate([phi @ x + gam @ u, i, e])

        return np.column_stack([f(c) for c in np.eye(2 * n + 2 * na)])

    def generalised_alpha(self, rho, substeps, jump):
        M, C, K, Bu = self.M, self.C, self.K, self.Bu
        n, na = Bu.shape
        am, af, be, g = params(rho)
        hs = self.h / substeps
        ratio = (1 - af) / (1 - am)
        cb, cg = hs * hs * be * ratio, hs * g * ratio
        S = np.linalg.inv(M + cg * C + cb * K)

        def f(z):
            q, v, qdd, a = (z[j * n:(j + 1) * n] for j in range(4))
            u, i, e = self.control(q, z[4 * n:4 * n + na], z[4 * n + na:])
            new = self.Minv @ (Bu @ u - C @ v - K @ q)
            if jump == "reaccelerate":
                a, qdd = a + new - qdd, new
            elif jump == "keep":
                qdd = new
            elif jump == "reset":
                a, qdd = new, new
            elif jump == "filtered":
                a, qdd = a + S @ (M @ (new - qdd)), new
            elif jump != "stale":
                raise ValueError(jump)
            for _ in range(substeps):
                ak = (af * qdd - am * a) / (1 - am)
                qs = q + hs * v + hs * hs * (0.5 - be) * a + hs * hs * be * ak
                vs = v + hs * (1 - g) * a + hs * g * ak
                x = S @ (Bu @ u - C @ vs - K @ qs)
                q, v, qdd, a = qs + cb * x, vs + cg * x, x, ak + ratio * x
            return np.concatenate([q, v, qdd, a, i, e])

        return np.column_stack([f(c) for c in np.eye(4 * n + 2 * na)])


def spectral_radius(m):
    return np.abs(np.linalg.eigvals(m)).max()


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("npz")
    p.add_argument("t", type=float)
    p.add_argument("h", type=float)
    p.add_argument("omega_b", type=float)
    p.add_argument("--rho", default="0.9")
    p.add_argument("--substeps", default="1,2,4")
    p.add_argument("--jump", default="reaccelerate")
    a = p.parse_args()
    loop = Loop(frozen(a.npz, a.t), a.h, a.omega_b)
    print(f"T = {a.t} s, h = {a.h} s, omega_b = {a.omega_b} rad/s: exact ZOH |z| = {spectral_radius(loop.exact()):.5f}")
    subs = [int(x) for x in a.substeps.split(",")]
    for rho in (float(x) for x in a.rho.split(",")):
        for jump in a.jump.split(","):
            zs = "  ".join(f"N={n}: {spectral_radius(loop.generalised_alpha(rho, n, jump)):.5f}" for n in subs)
            print(f"  rho_inf = {rho}, {jump}: {zs}")


if __name__ == "__main__":
    main()
