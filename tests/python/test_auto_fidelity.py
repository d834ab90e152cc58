"""fidelity = auto (issue 14): for tipTolerance 1 mm, 0.1 mm, 0.01 mm the
fidelity the FMU chooses has, in the closed loop of
examples/two_link_planar/closed_loop.py (the decoupled PID at omega_b =
12 rad/s, 1 ms) run through fmpy with that fidelity fixed, an output-point
error against the nonlinear run within the tolerance, and the next cheaper
candidate exceeds it (or fails); the same on the one-link spin-up (no
actuators: the feedforward only, at its 10 ms step; also at 50 mm, where a
reduced model passes). The choice is exposed as outputs.

The same on the spatial arm (examples/arm3d/closed_loop.py, soft: ω_b =
12 rad/s, 1 ms, maxStep h/4, the proportional action inside the plant,
Kp[i] = ω_b² M̄ee0,ii(0), subtracted from the controller's law, in every run:
the arm's AMI setting), the experiment shortened to 1.2 s (the motion and
0.2 s of settling): there every cheaper candidate exceeds the tolerance or
fails, not only the next one.
"""
import math
import pathlib
import sys

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "examples" / "two_link_planar"))
import closed_loop  # noqa: E402
import importlib.util  # noqa: E402

_spec = importlib.util.spec_from_file_location("arm3d_closed_loop", ROOT / "examples" / "arm3d" / "closed_loop.py")
arm_loop = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(arm_loop)

SCENES = {
    "two_link": (ROOT / "examples" / "two_link_planar" / "scene.toml", 1e-3, 12.0),
    "one_link": (ROOT / "examples" / "one_link" / "scene.toml", 1e-2, 0.0),
}
NAMES = {1: "nonlinear", 2: "perturbation", 3: "ami"}


def candidates(max_modes=8):
    """The FMU's candidate order (src/mechanism/auto.rs): (fidelity, modes, correction)."""
    c = [("ami", n, k) for n in range(1, max_modes + 1) for k in (1, 3, 2)]
    return c + [("perturbation", None, None), ("nonlinear", None, None)]


def error(r, ref, dims=2):
    """max over steps and output points of |r_P - r_P,nonlinear| [m] (dims: 2 planar, 3 spatial)."""
    a, b = np.array(r["points"]), np.array(ref["points"])
    d = (a - b).reshape(len(a), -1, dims)
    return float(np.sqrt((d ** 2).sum(axis=2)).max())


@pytest.fixture(scope="module")
def runs(fmu_factory):
    cache = {}

    def run(case, fidelity, modes=None, correction=None, reals=None):
        scene, h, wb = SCENES[case]
        key = (case, fidelity, modes, correction, tuple(sorted((reals or {}).items())))
        if key not in cache:
            params = dict(reals or {})
            if correction:
                params["modeCorrection"] = correction
            cache[key] = closed_loop.run(str(fmu_factory(scene)), fidelity=fidelity, modes=modes, h=h,
                                         omega_b=wb, params=params, stop_on_failure=True)
        return cache[key]

    return run


CASES = [(c, t) for t in (1e-3, 1e-4, 1e-5) for c in SCENES] + [("one_link", 5e-2)]


@pytest.mark.parametrize("case,tol", CASES)
def test_the_chosen_fidelity_is_within_the_tolerance_and_the_next_cheaper_is_not(runs, case, tol):
    wb = SCENES[case][2]
    auto = runs(case, "auto", reals={"tipTolerance": tol, "autoBandwidth": wb})
    fid, modes, corr, estimate = auto["chosen"]
    ref = runs(case, "nonlinear")
    assert ref["failure"] is None
    chosen = (NAMES[fid], modes if fid == 3 else None, corr if fid == 3 else None)
    cands = candidates()
    k = cands.index(chosen)
    fixed = runs(case, chosen[0], chosen[1], chosen[2])
    assert fixed["failure"] is None
    actual = error(fixed, ref)
    # the auto run is the chosen fidelity itself
    assert error(auto, fixed) == 0.0
    assert actual <= tol, (chosen, actual)
    # the estimate is the error of the representative loop, which here is this loop
    assert math.isclose(estimate, actual, rel_tol=1e-9, abs_tol=1e-15) or fid == 1, (estimate, actual)
    print(f"\n{case} tol {tol:g} m: {chosen} actual {actual:.3e} m, estimate {estimate:.3e} m")
    if k > 0:
        c = cands[k - 1]
        cheaper = runs(case, *c)
        worse = cheaper["failure"] is not None or error(cheaper, ref) > tol
        assert worse, (c, error(cheaper, ref))
        print(f"  next cheaper {c}: " + ("failed" if cheaper["failure"] else f"{error(cheaper, ref):.3e} m"))


ARM = ROOT / "examples" / "arm3d" / "scene.toml"
ARM_T_END, ARM_WB = 1.2, 12.0


@pytest.fixture(scope="module")
def arm_runs(fmu_factory):
    cache = {}

    def run(fidelity, modes=None, correction=None, reals=None):
        key = (fidelity, modes, correction, tuple(sorted((reals or {}).items())))
        if key not in cache:
            params = dict(reals or {})
            if correction:
                params["modeCorrection"] = correction
            cache[key] = arm_loop.run(str(fmu_factory(ARM)), "soft", fidelity, modes, kp_in_plant=True,
                                      t_end=ARM_T_END, stop_on_failure=True, params=params)
        return cache[key]

    return run


@pytest.mark.parametrize("tol", [1e-3, 1e-4, 1e-5])
def test_arm_chosen_fidelity_is_within_the_tolerance_and_every_cheaper_one_is_not(arm_runs, tol):
    auto = arm_runs("auto", reals={"tipTolerance": tol, "autoBandwidth": ARM_WB})
    assert auto["failure"] is None, auto["failure"]
    fid, modes, corr, estimate = auto["chosen"]
    ref = arm_runs("nonlinear")
    assert ref["failure"] is None
    chosen = (NAMES[fid], modes if fid == 3 else None, corr if fid == 3 else None)
    cands = candidates()
    k = cands.index(chosen)
    fixed = arm_runs(*chosen)
    assert fixed["failure"] is None
    actual = error(fixed, ref, 3)
    assert error(auto, fixed, 3) == 0.0
    assert actual <= tol, (chosen, actual)
    # the representative loop is this loop (Kp in the plant taken off the PID)
    assert math.isclose(estimate, actual, rel_tol=1e-9, abs_tol=1e-15) or fid == 1, (estimate, actual)
    print(f"\narm tol {tol:g} m: {chosen} actual {actual:.3e} m, estimate {estimate:.3e} m, "
          f"loop CPU {fixed['cpu_time']:.3f} s (nonlinear {ref['cpu_time']:.3f} s)")
    for c in cands[:k]:
        cheaper = arm_runs(*c)
        worse = cheaper["failure"] is not None or error(cheaper, ref, 3) > tol
        assert worse, (c, error(cheaper, ref, 3))
    if k > 0:
        c = arm_runs(*cands[k - 1])
        print(f"  next cheaper {cands[k - 1]}: " + ("failed" if c["failure"] else f"{error(c, ref, 3):.3e} m"))
