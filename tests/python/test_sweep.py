"""The Dask sweep (examples/sweep/sweep.py) on the spatial arm: ONE FMU,
the payload through its tunable parameter `masses.tip.m`.

Claims: the parameter reaches the physics as a point mass at the tip (the
nominal mass matrix, the gravity feedforward and the static sag change by
the amounts of an independent rigid-body / unit-load calculation); the same
cases give the same rows on a LocalCluster as run serially, bit for bit
(perturbation and AMI, a diverging case among them); a diverging case is
reported with its time and the FMU's reason; the planar arm sweeps with the
same code (`--scene`), and a payload parameter the FMU lacks is a usage
error.
"""
import csv
import math
import pathlib
import sys

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "examples" / "sweep"))
import sweep  # noqa: E402
from fmu_util import Slave  # noqa: E402

ARM = ROOT / "examples" / "arm3d" / "scene.toml"
PLANAR = ROOT / "examples" / "two_link_planar" / "scene.toml"
OMEGAS, PAYLOADS, T_END = [6.0, 24.0], [0.5, 2.0], 0.1
G = 9.81  # [m/s²], the scene's gravity
# the arm in its initial configuration A (scene.toml): O = shoulder = yaw
# axis origin, elbow E, tip T [m]; both links 1.0 m, EIy = EIz [N m²]
O, E, T = np.zeros(3), np.array([0.2680000000000001, 0.0, 0.9634189120003821]), np.array([0.536, 0.0, 0.0])
EI = 2.21565e4


@pytest.fixture(scope="module")
def arm(tmp_path_factory):
    """(FMU bytes, FMU path, loop bundle, payload parameter) of the arm: the one FMU of every case."""
    out = tmp_path_factory.mktemp("sweep_arm")
    fmu = sweep.build_fmu(str(ARM), str(out))
    path = str(out / "plant.fmu")
    return fmu, path, sweep.loop_bundle(str(ARM)), sweep.payload_parameter(path, "masses.tip.m")


def at_start(path, param, mass, fidelity):
    s = Slave(path, start={param: mass}, integers={"fidelity": fidelity}, stop_time=T_END)
    try:
        mee = np.array(s.get(*[f"Mee[{i},{j}]" for i in (1, 2, 3) for j in (1, 2, 3)])).reshape(3, 3)
        return mee, np.array(s.get("u0[1]", "u0[2]", "u0[3]")), np.array(s.get("tip.dx", "tip.dy", "tip.dz"))
    finally:
        s.close()


@pytest.mark.parametrize("fidelity", [1, 2], ids=["nonlinear", "perturbation"])
def test_payload_parameter_reaches_the_physics_as_a_point_mass_at_the_tip(arm, fidelity):
    _, path, _, param = arm
    (m1, u1, d1), (m2, u2, d2) = (at_start(path, param, m, fidelity) for m in (1.0, 3.0))
    dm = 2.0
    # mass matrix: a point mass at T adds dm JᵀJ, J[:, i] = a_i × (T − p_i)
    # (yaw: z at O; shoulder: −y at O; elbow: −y at E)
    axes = [(np.array([0.0, 0.0, 1.0]), O), (np.array([0.0, -1.0, 0.0]), O), (np.array([0.0, -1.0, 0.0]), E)]
    J = np.column_stack([np.cross(a, T - p) for a, p in axes])
    assert np.allclose(m2 - m1, dm * J.T @ J, rtol=0, atol=1e-9), (m2 - m1, dm * J.T @ J)
    # feedforward at t = 0 (at rest, zero acceleration): the payload's weight
    # on the horizontal levers, shoulder x_T, elbow x_T − x_E; none on the yaw
    assert np.allclose(u2 - u1, dm * G * np.array([0.0, T[0], T[0] - E[0]]), rtol=0, atol=1e-9), u2 - u1
    # static sag of the start (joints held: the frame O–E–T clamped at O,
    # rigid at E; bending only, elongation rigid): unit-load method with the
    # moment of the vertical load P = dm g, M(s) = P (x_T − x(s)):
    #   dz = −P/EI ∫ (x_T − x)² ds,  dx = −P/EI ∫ (x_T − x)(z − z_T) ds
    s = np.linspace(0.0, 1.0, 20001)
    frame = [O + np.outer(s, E - O), E + np.outer(s, T - E)]
    iz = sum(np.trapezoid((T[0] - r[:, 0]) ** 2, s) for r in frame)
    ix = sum(np.trapezoid((T[0] - r[:, 0]) * (r[:, 2] - T[2]), s) for r in frame)
    sag = -dm * G / EI * np.array([ix, 0.0, iz])
    got = d2 - d1
    print(f"\nfidelity {fidelity}: Δtip(0) {got} m, unit-load {sag} m")
    assert got[1] == 0.0
    # 1 %: the axial compression of the links (P/P_cr ≈ 0.2 %) is not in the unit-load figure
    assert abs(got[0] - sag[0]) <= 0.01 * abs(sag[0]) and abs(got[2] - sag[2]) <= 0.01 * abs(sag[2])


@pytest.fixture(scope="module")
def sweeps(arm):
    """{fidelity: (serial rows, LocalCluster rows)} of the small sweep."""
    from distributed import Client, LocalCluster

    fmu, _, bundle, param = arm
    fids = ["perturbation", "ami"]
    serial = {f: sweep.run_serial(fmu, bundle, OMEGAS, PAYLOADS, param, f, None, T_END, 1e-3, show_progress=False)
              for f in fids}
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with Client(cluster) as client:
            dask = {f: sweep.run_dask(client, fmu, bundle, OMEGAS, PAYLOADS, param, f, None, T_END, 1e-3,
                                      show_progress=False) for f in fids}
    return {f: (serial[f], dask[f]) for f in fids}


@pytest.mark.parametrize("fidelity", ["perturbation", "ami"])
def test_local_cluster_sweep_equals_serial_bit_for_bit(sweeps, fidelity):
    serial, parallel = sweeps[fidelity]
    assert len(serial) == len(parallel) == 4
    for s, p in zip(serial, parallel):
        for k in sweep.FIELDS:
            same = (s[k] == p[k]) or (isinstance(s[k], float) and math.isnan(s[k]) and math.isnan(p[k]))
            assert same, f"{k}: serial {s[k]!r} vs dask {p[k]!r}"
    assert [(r["omega_b"], r["payload"]) for r in serial] == sweep.cases(OMEGAS, PAYLOADS)
    # real closed loops with the payload set per case: at ω_b = 6 rad/s the
    # heavier payload sags (and deviates) more (the sag test above)
    low = [r for r in serial if r["omega_b"] == 6.0]
    assert not any(r["diverged"] for r in low)
    assert 0 < low[0]["max_tip"] < low[1]["max_tip"], low


def test_diverging_case_reports_time_and_reason(sweeps):
    # ω_b = 24 rad/s with 2 kg at 1 ms: the sampled loop diverges within 0.03 s
    # (0.5 kg stays stable: the stable region shrinks as ω_b × payload grows).
    # Perturbation only: the AMI with 4 modes truncates the mode that goes
    # unstable (README, "Parameter sweeps on Dask").
    r = {(x["omega_b"], x["payload"]): x for x in sweeps["perturbation"][0]}
    bad, good = r[(24.0, 2.0)], r[(24.0, 0.5)]
    assert bad["diverged"] and 0 < bad["failed_at"] < T_END, bad
    assert "diverged" in bad["reason"], bad["reason"]
    assert math.isfinite(bad["max_tip"])
    assert not good["diverged"] and math.isnan(good["failed_at"]) and good["reason"] == ""


def test_planar_arm_sweeps_with_the_same_code_and_a_missing_parameter_is_a_usage_error(tmp_path, capsys):
    out = tmp_path / "planar"
    code = sweep.main(["--scene", str(PLANAR), "--serial", "--omega-b", "12", "--payload", "0.5,1",
                       "--t-end", "0.05", "--out", str(out)])
    assert code == 0
    with open(out / "sweep.csv") as f:
        rows = list(csv.DictReader(f))
    assert [float(r["payload [kg]"]) for r in rows] == [0.5, 1.0]
    assert all(r["diverged"] == "False" for r in rows) and rows[0]["max_tip [m]"] != rows[1]["max_tip [m]"]
    assert (out / "sweep_tip.png").stat().st_size > 0 and (out / "sweep_stability.png").stat().st_size > 0
    code = sweep.main(["--scene", str(PLANAR), "--serial", "--payload-param", "masses.nowhere.m",
                       "--out", str(tmp_path / "bad")])
    assert code == 2
    assert "no physics parameter `masses.nowhere.m`" in capsys.readouterr().err
