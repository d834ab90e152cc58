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
import sys
import zipfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import fmi_loop  # noqa: E402  (examples/fmi_loop.py: the loop, shared with examples/arm3d)
from fmi_loop import FidelityUnavailable, callbacks, fidelity_item, gains, release  # noqa: E402,F401
from rigid_two_link import RigidTwoLink  # noqa: E402


def _rigid_mee(unzipdir):
    return RigidTwoLink(os.path.join(unzipdir, "resources", "scene.toml")).mee


def run(fmu_path, fidelity="perturbation", modes=None, h=1e-3, t_end=None, omega_b=12.0, zeta=0.8,
        stop_on_failure=False, params=None):
    """Run the closed loop; return a dict with the time series and summary figures
    (fmi_loop.run: h [s] communication step, t_end [s] (default: the FMU's
    default experiment), omega_b [rad/s] bandwidth, zeta damping ratio; a
    failing fmi2DoStep raises FMICallException, unless stop_on_failure: then
    the result's `failure` is (t [s], the FMU's last message)). M̄ee0 from the
    FMU's Mee[i,j] outputs, else from rigid_two_link.py; params: further start
    values {name: value} (e.g. modeCorrection, tipTolerance)."""
    return fmi_loop.run(fmu_path, fidelity, modes, h, t_end, omega_b, zeta, stop_on_failure=stop_on_failure,
                        params=params, mee_fallback=_rigid_mee, instance_name="two_link_closed_loop")


def write_csv(r, path):
    fmi_loop.write_csv(r, path, time_column="t")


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
