"""fmpy validation of the LTV plant FMU (built by fmu-build from scenes)."""
import importlib.util
import math
import subprocess
import sys

import numpy as np
import pytest
import scipy.linalg
from fmpy import simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from conftest import ROOT, example_scenes
from fmu_util import Slave

HERE = ROOT / "tests" / "python"


def one_dof(m, c, k, q0=None):
    a = dict(t=np.array([0.0]), M=np.array([[m]]), C=np.array([[c]]), K=np.array([[k]]),
             B=np.array([[1.0]]), Cy=np.array([[1.0]]))
    if q0 is not None:
        a["q0"] = np.array([q0])
    return a


@pytest.mark.parametrize("scene", example_scenes(), ids=lambda p: str(p.parent.relative_to(ROOT)))
def test_every_example_fmu_passes_fmpy_validation(fmu_factory, scene):
    assert validate_fmu(str(fmu_factory(scene))) == []


def test_make_data_reproduces_the_committed_oscillator_npz(tmp_path):
    out = tmp_path / "osc.npz"
    subprocess.run([sys.executable, str(ROOT / "examples/ltv_oscillator/make_data.py"), str(out)], check=True)
    fresh = np.load(out)
    committed = np.load(ROOT / "examples/ltv_oscillator/oscillator.npz")
    assert sorted(fresh.files) == sorted(committed.files)
    for name in fresh.files:
        np.testing.assert_array_equal(fresh[name], committed[name], err_msg=name)


def test_step_force_response_converges_at_second_order_in_max_step(ltv_case):
    # undamped m q'' + k q = F from rest: q = F/k (1 - cos w t)
    m, k, F = 1.0, 400.0, 2.0
    w = math.sqrt(k / m)
    fmu = str(ltv_case("step1dof", one_dof(m, 0.0, k), "[experiment]\nstop_time = 1.0\nstep_size = 0.05"))
    sig = np.array([(0.0, F), (1.0, F)], dtype=[("time", np.float64), ("u[1]", np.float64)])
    hs = [0.01, 0.005, 0.0025, 0.00125]
    errs = []
    for h in hs:
        r = simulate_fmu(fmu, input=sig, start_values={"maxStep": h}, stop_time=1.0,
                         output_interval=0.05, output=["y[1]"])
        exact = F / k * (1.0 - np.cos(w * r["time"]))
        errs.append(np.max(np.abs(r["y[1]"] - exact)) / (2 * F / k))
    slope = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert abs(slope - 2.0) < 0.3, (slope, errs)
    assert errs[-1] < 1e-3, errs


def zoh_reference(M, C, K, B, Cy, us, H):
    n = M.shape[0]
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ K, -Minv @ C]])
    Bc = np.vstack([np.zeros((n, B.shape[1])), Minv @ B])
    aug = np.zeros((2 * n + B.shape[1],) * 2)
    aug[: 2 * n, : 2 * n] = A * H
    aug[: 2 * n, 2 * n :] = Bc * H
    E = scipy.linalg.expm(aug)
    Ad, Bd = E[: 2 * n, : 2 * n], E[: 2 * n, 2 * n :]
    x = np.zeros(2 * n)
    ys = []
    for u in us:
        x = Ad @ x + Bd @ u
        ys.append(Cy @ x[:n])
    return np.array(ys)


def test_constant_damped_2dof_matches_exact_zero_order_hold_discretisation(ltv_case):
    M = np.diag([1.0, 2.0])
    K = np.array([[300.0, -100.0], [-100.0, 100.0]])
    C = np.array([[0.6, -0.2], [-0.2, 0.2]])
    B = np.array([[1.0, 0.0], [0.0, 0.5]])
    Cy = np.array([[1.0, 0.0], [1.0, -1.0]])
    fmu = ltv_case("zoh2dof", dict(t=np.array([0.0]), M=M, C=C, K=K, B=B, Cy=Cy),
                   "[experiment]\nstop_time = 10.0\nstep_size = 0.05")
    H, steps = 0.05, 60
    rng = np.random.default_rng(7)
    us = rng.uniform(-1.0, 1.0, size=(steps, 2))
    ref = zoh_reference(M, C, K, B, Cy, us, H)
    scale = np.max(np.abs(ref))
    errs = []
    for max_step in [1e-3, 5e-4]:
        s = Slave(fmu, start={"maxStep": max_step})
        try:
            ys = []
            for u in us:
                s.set(**{"u[1]": u[0], "u[2]": u[1]})
                s.step(H)
                ys.append(s.get("y[1]", "y[2]"))
        finally:
            s.close()
        errs.append(np.max(np.abs(np.array(ys) - ref)) / scale)
    # trapezoidal phase error of the fastest mode after T = steps*H: w^3 h^2 T / 12
    w_max = math.sqrt(max(np.linalg.eigvals(np.linalg.solve(M, K)).real))
    bound = w_max**3 * 1e-3**2 * steps * H / 12
    assert errs[0] < bound, (errs, bound)
    # second order: halving maxStep quarters the error
    assert 3.0 < errs[0] / errs[1] < 5.0, errs


@pytest.mark.parametrize("rho", [1.0, 0.5])
def test_step_100_periods_of_the_stiff_mode_stays_bounded(ltv_case, rho):
    k, q0 = 1e6, 1e-3
    w = math.sqrt(k)
    H = 100 * 2 * math.pi / w
    fmu = ltv_case(f"stiff{rho}", one_dof(1.0, 0.0, k, q0=q0), f"[experiment]\nstop_time = 100.0\nstep_size = {H}")
    s = Slave(fmu, start={"maxStep": H, "rhoInf": rho})
    try:
        ys, energies = [], []
        for _ in range(60):
            s.step(H)
            q, v = s.get("dq[1]", "dqd[1]")
            ys.append(abs(q))
            energies.append(0.5 * v * v + 0.5 * k * q * q)
    finally:
        s.close()
    e0 = 0.5 * k * q0 * q0
    assert max(ys) <= q0 * (1 + 1e-9), max(ys)
    if rho == 1.0:
        assert max(abs(e - e0) for e in energies) < 1e-6 * e0
    else:
        # damped by rho per step after the start
        assert energies[-1] < 1e-20 * e0, energies[-1]


def load_closed_loop():
    spec = importlib.util.spec_from_file_location("closed_loop", ROOT / "examples/ltv_oscillator/closed_loop.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_closed_loop_pi_controller_settles(oscillator_fmu):
    r = load_closed_loop().run(str(oscillator_fmu))
    sp = r["setpoint"]
    assert abs(r["final_error"]) < 1e-2 * sp, r["final_error"]
    tail = [abs(sp - y) for t, y in zip(r["t"], r["y"]) if t >= r["t"][-1] - 2.0]
    assert max(tail) < 2e-2 * sp
    assert r["overshoot"] < 0.1


def run_steps(s, n, h=0.05, t_phase=0.0):
    out = []
    for i in range(n):
        s.set(**{"u[1]": math.sin(3.0 * (s.t + t_phase))})
        s.step(h)
        out.append(s.get("y[1]", "y[2]", "dq[1]", "dq[2]", "dqd[1]", "dqd[2]"))
    return np.array(out)


@pytest.mark.parametrize("rho", [1.0, 0.4])
def test_get_and_set_fmu_state_roll_back_bit_identically(oscillator_fmu, rho):
    s = Slave(oscillator_fmu, start={"rhoInf": rho, "maxStep": 0.01})
    try:
        run_steps(s, 20)
        state = s.fmu.getFMUstate()
        t_saved = s.t
        first = run_steps(s, 20)
        s.fmu.setFMUstate(state)
        s.t = t_saved
        second = run_steps(s, 20)
        s.fmu.freeFMUstate(state)
    finally:
        s.close()
    assert np.array_equal(first.view(np.uint64), second.view(np.uint64))


def test_serialized_state_continues_bit_identically_in_a_fresh_process(oscillator_fmu, tmp_path):
    worker = HERE / "serialize_worker.py"
    a = tmp_path / "a.npy"
    b = tmp_path / "b.npy"
    blob = tmp_path / "state.bin"
    subprocess.run([sys.executable, str(worker), "save", str(oscillator_fmu), str(blob), str(a)], check=True, cwd=HERE)
    subprocess.run([sys.executable, str(worker), "load", str(oscillator_fmu), str(blob), str(b)], check=True, cwd=HERE)
    ya, yb = np.load(a), np.load(b)
    assert ya.shape == yb.shape and ya.size > 0
    assert np.array_equal(ya.view(np.uint64), yb.view(np.uint64))


def test_nan_input_is_an_fmi_error(oscillator_fmu):
    s = Slave(oscillator_fmu)
    try:
        s.step(0.05)
        # the FMI gate may reject the value at fmi2SetReal already, else fmi2DoStep must
        with pytest.raises(FMICallException) as e:
            s.set(**{"u[1]": float("nan")})
            s.step(0.05)
        assert e.value.status == 3
        assert any("u[1]" in m for _, _, m in s.messages), s.messages
    finally:
        s.close()


def test_stepping_past_stop_time_is_an_fmi_error(oscillator_fmu):
    s = Slave(oscillator_fmu, stop_time=0.1)
    try:
        s.step(0.05)
        s.step(0.05)
        with pytest.raises(FMICallException) as e:
            s.step(0.05)
        assert e.value.status == 3
    finally:
        s.close()


def test_wrong_communication_point_is_an_fmi_error_with_a_logged_message(oscillator_fmu):
    s = Slave(oscillator_fmu)
    try:
        s.step(0.05)
        with pytest.raises(FMICallException) as e:
            s.fmu.doStep(currentCommunicationPoint=0.5, communicationStepSize=0.05)
        assert e.value.status == 3
        assert any(st == 3 and "0.5" in m for st, _, m in s.messages), s.messages
    finally:
        s.close()
