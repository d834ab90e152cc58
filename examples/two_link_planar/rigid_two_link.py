"""Rigid-link model of a planar two-link arm scene (examples/two_link_planar).

Independent of the Rust engine: the textbook joint-space dynamics of two
uniform links (mass ρA L, rotary inertia ρI L) with point masses (m, J) on the
link nodes, read from the scene TOML. Used by closed_loop.py as the fallback
decoupling matrix M̄ee0(t) when an FMU does not output `Mee[i,j]`, and by the
tests as an independent check of the FMU's `Mee[i,j]` and `u0[i]`.

Contract: the scene has hinges `shoulder` (ground → upper arm) and `elbow`
(upper arm → forearm) with trapezoid motions (shape smooth or constant),
links `[[links]]` in the order upper arm, forearm, rigid elongation, and
point masses on the shoulder, elbow, forearm and tip nodes; no gravity.
"""
import math
import tomllib


class Trapezoid:
    """Accelerate–cruise–decelerate motion (src/engine/trajectory.rs Trapezoid)."""

    def __init__(self, spec):
        self.e0, self.e1 = spec["e0"], spec["e1"]
        self.t0 = spec.get("t0", 0.0)
        self.ta, self.td, self.T = spec["t_acc"], spec["t_dec"], spec["duration"]
        self.smooth = spec.get("shape", "smooth") == "smooth"
        self.v = 2.0 * (self.e1 - self.e0) / (2.0 * self.T - self.ta - self.td)

    def _phase(self, ta, tau):
        if not self.smooth:
            return 0.5 * ta * tau * tau, tau, 1.0 / ta
        k = 2.0 * math.pi
        return ta * (0.5 * tau * tau + (math.cos(k * tau) - 1.0) / k**2), tau - math.sin(k * tau) / k, (1.0 - math.cos(k * tau)) / ta

    def __call__(self, t):
        """(e [rad], ė [rad/s], ë [rad/s²]) at t [s]."""
        tau = t - self.t0
        if tau <= 0.0:
            return self.e0, 0.0, 0.0
        if tau >= self.T:
            return self.e1, 0.0, 0.0
        v = self.v
        if tau < self.ta:
            p, r, a = self._phase(self.ta, tau / self.ta)
            return self.e0 + v * p, v * r, v * a
        if tau <= self.T - self.td:
            return self.e0 + v * (0.5 * self.ta + tau - self.ta), v, 0.0
        p, r, a = self._phase(self.td, (self.T - tau) / self.td)
        return self.e1 - v * p, v * r, -v * a


class RigidTwoLink:
    """M(e) [kg m²] and inverse dynamics u0 [N m] of the scene's rigid arm."""

    def __init__(self, scene_path):
        with open(scene_path, "rb") as f:
            s = tomllib.load(f)
        pos = {n["name"]: n["position"] for n in s["nodes"]}
        upper, fore = s["links"]
        p, q = (pos[n] for n in upper["nodes"])
        r, tip = (pos[n] for n in fore["nodes"])
        self.l1 = math.dist(p, q)
        self.l2 = math.dist(r, tip)
        self.m1, self.m2 = upper["rhoA"] * self.l1, fore["rhoA"] * self.l2
        self.j1, self.j2 = upper.get("rhoI", 0.0) * self.l1, fore.get("rhoI", 0.0) * self.l2
        mass = {n: (0.0, 0.0) for n in pos}
        for m in s.get("masses", []):
            a, b = mass[m["node"]]
            mass[m["node"]] = (a + m.get("m", 0.0), b + m.get("J", 0.0))
        # Nodes turning with the upper arm: its root and end; with the forearm: its root and tip.
        self.m_e = mass[upper["nodes"][1]][0] + mass[fore["nodes"][0]][0]
        self.j_up = mass[upper["nodes"][0]][1] + mass[upper["nodes"][1]][1]
        self.m_t, self.j_fore = mass[fore["nodes"][1]][0], mass[fore["nodes"][0]][1] + mass[fore["nodes"][1]][1]
        # Initial relative elbow angle θ2A.
        a1 = math.atan2(q[1] - p[1], q[0] - p[0])
        a2 = math.atan2(tip[1] - r[1], tip[0] - r[0])
        self.th2a = a2 - a1
        motions = {m["name"]: m for m in s["motions"]}
        drives = {a["hinge"]: a["motion"] for a in s["actuators"]}
        self.motions = [Trapezoid(motions[drives["shoulder"]]), Trapezoid(motions[drives["elbow"]])]

    def mass(self, e):
        """(M row-major [[M11, M12], [M21, M22]], h) at joint deviations e [rad] from the initial configuration."""
        l1, l2, m1, m2, mt = self.l1, self.l2, self.m1, self.m2, self.m_t
        s2, c2 = math.sin(self.th2a + e[1]), math.cos(self.th2a + e[1])
        m22 = m2 * l2 * l2 / 3.0 + self.j2 + mt * l2 * l2 + self.j_fore
        m12 = m22 + (0.5 * m2 + mt) * l1 * l2 * c2
        m11 = m1 * l1 * l1 / 3.0 + self.j1 + self.j_up + (self.m_e + m2 + mt) * l1 * l1 + 2.0 * (0.5 * m2 + mt) * l1 * l2 * c2 + m22
        h = -l1 * l2 * s2 * (0.5 * m2 + mt)
        return [[m11, m12], [m12, m22]], h

    def nominal(self, t):
        """Nominal (e, ė, ë) of both joints at t [s]."""
        a, b = self.motions[0](t), self.motions[1](t)
        return (a[0], b[0]), (a[1], b[1]), (a[2], b[2])

    def u0(self, t):
        """Rigid-link feedforward u0(t) [N m] (inverse dynamics of the nominal motion)."""
        e, ed, edd = self.nominal(t)
        m, h = self.mass(e)
        return [
            m[0][0] * edd[0] + m[0][1] * edd[1] + h * (2.0 * ed[0] * ed[1] + ed[1] ** 2),
            m[1][0] * edd[0] + m[1][1] * edd[1] - h * ed[0] ** 2,
        ]

    def mee(self, t):
        """Nominal joint-space mass matrix M̄ee0(t) [kg m²]."""
        return self.mass(self.nominal(t)[0])[0]
