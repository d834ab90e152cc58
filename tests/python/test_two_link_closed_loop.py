"""The two-link planar example's closed loop (examples/two_link_planar/closed_loop.py)
driven through fmpy for every fidelity with one unchanged script (issue 5;
slide 20: the fidelities agree).

Figures are printed (pytest -s) and asserted against the deviation amplitude:
perturbation vs nonlinear within 10 % of max |δe| and of the max tip
deviation; AMI with 4 modes within the perturbation-vs-nonlinear difference.
"""
import importlib.util
import subprocess
import sys

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from conftest import ROOT

EXAMPLE = ROOT / "examples" / "two_link_planar"


def _load(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLE / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(EXAMPLE))
    spec.loader.exec_module(mod)
    return mod


closed_loop = _load("closed_loop")
rigid_two_link = _load("rigid_two_link")


@pytest.fixture(scope="module")
def fmu(fmu_factory):
    return fmu_factory(EXAMPLE / "scene.toml")


@pytest.fixture(scope="module")
def runs(fmu):
    """Closed-loop runs by fidelity (computed once per module)."""
    cache = {}

    def get(fidelity, modes=None):
        key = (fidelity, modes)
        if key not in cache:
            try:
                cache[key] = closed_loop.run(str(fmu), fidelity, modes)
            except closed_loop.FidelityUnavailable as e:
                cache[key] = e
        r = cache[key]
        if isinstance(r, Exception):
            pytest.skip(f"{fidelity}: {r}")
        return r

    return get


def differences(a, b):
    """(max |δe_a − δe_b| [rad], max |tip_a − tip_b| [m]) over the common time grid."""
    assert a["t"] == b["t"]
    de = np.abs(np.array(a["de"]) - np.array(b["de"])).max()
    tip = np.abs(np.array(a["tip"]) - np.array(b["tip"])).max()
    return de, tip


def test_fmpy_validates_the_two_link_fmu(fmu):
    assert validate_fmu(str(fmu)) == []
    names = {v.name for v in read_model_description(str(fmu)).modelVariables}
    for n in ["fidelity", "du[1]", "du[2]", "de[1]", "de[2]", "tip.dx", "tip.dy"]:
        assert n in names


def test_decoupled_pid_tracks_the_nominal_motion_for_nonlinear_and_perturbation(runs):
    for fid in ["nonlinear", "perturbation"]:
        r = runs(fid)
        print(
            f"{fid}: max |de| {1e3 * r['max_de']:.3f} mrad, max tip deviation {1e3 * r['max_tip']:.3f} mm, "
            f"final de {[round(1e3 * x, 4) for x in r['final_de']]} mrad, loop {r['wall_time']:.2f} s"
        )
        # Flexible links under the rigid-link feedforward: the deviations are
        # real (> 0.1 mrad), bounded (< 10 mrad) and settle (< 0.2 mrad at 1.5 s).
        assert 1e-4 < r["max_de"] < 1e-2
        assert max(abs(x) for x in r["final_de"]) < 2e-4


def test_perturbation_agrees_with_nonlinear_within_10_percent_of_the_deviation(runs):
    nl, pm = runs("nonlinear"), runs("perturbation")
    dde, dtip = differences(nl, pm)
    print(
        f"perturbation vs nonlinear: max |Δde| {1e3 * dde:.4f} mrad ({100 * dde / nl['max_de']:.1f} % of "
        f"{1e3 * nl['max_de']:.3f}), max |Δtip| {1e3 * dtip:.4f} mm ({100 * dtip / nl['max_tip']:.1f} % of "
        f"{1e3 * nl['max_tip']:.3f})"
    )
    assert dde < 0.10 * nl["max_de"]
    assert dtip < 0.10 * nl["max_tip"]


def test_ami_with_4_modes_is_within_the_perturbation_vs_nonlinear_difference(runs):
    nl, pm = runs("nonlinear"), runs("perturbation")
    ami = runs("ami", 4)
    ref_de, ref_tip = differences(nl, pm)
    dde, dtip = differences(ami, pm)
    nde, ntip = differences(ami, nl)
    print(
        f"ami(4) vs perturbation: max |Δde| {1e3 * dde:.4f} mrad, max |Δtip| {1e3 * dtip:.4f} mm; "
        f"vs nonlinear: {1e3 * nde:.4f} mrad, {1e3 * ntip:.4f} mm; "
        f"perturbation vs nonlinear: {1e3 * ref_de:.4f} mrad, {1e3 * ref_tip:.4f} mm"
    )
    assert dde <= ref_de and dtip <= ref_tip


def test_fmu_decoupling_matrix_and_feedforward_match_the_rigid_link_model(fmu):
    """Mee[i,j], u0[i] (issue 5 item 5) against rigid_two_link.py (textbook dynamics)."""
    names = {v.name for v in read_model_description(str(fmu)).modelVariables}
    if "Mee[1,1]" not in names or "u0[1]" not in names:
        pytest.skip("the FMU has no Mee[i,j]/u0[i] outputs yet (closed_loop.py falls back to rigid_two_link.py)")
    from fmpy import simulate_fmu

    out = ["Mee[1,1]", "Mee[1,2]", "Mee[2,1]", "Mee[2,2]", "u0[1]", "u0[2]"]
    res = simulate_fmu(str(fmu), stop_time=1.5, step_size=0.01, output=out)
    model = rigid_two_link.RigidTwoLink(EXAMPLE / "scene.toml")
    for row in res:
        m = model.mee(row["time"])
        u = model.u0(row["time"])
        for i in range(2):
            assert row[f"u0[{i + 1}]"] == pytest.approx(u[i], rel=1e-6, abs=1e-6)
            for j in range(2):
                assert row[f"Mee[{i + 1},{j + 1}]"] == pytest.approx(m[i][j], rel=1e-9, abs=1e-12)


def test_rigid_model_matches_the_scene_geometry():
    """rigid_two_link.py reads the documented links and points: tip at A, then at B."""
    m = rigid_two_link.RigidTwoLink(EXAMPLE / "scene.toml")
    assert m.l1 == pytest.approx(0.6) and m.l2 == pytest.approx(0.6)
    th1a = -0.8410686705679302

    def tip(e):
        a1 = th1a + e[0]
        a2 = a1 + m.th2a + e[1]
        return m.l1 * np.cos(a1) + m.l2 * np.cos(a2), m.l1 * np.sin(a1) + m.l2 * np.sin(a2)

    assert tip(m.nominal(0.0)[0]) == pytest.approx((0.8, 0.0), abs=1e-12)
    assert tip(m.nominal(1.0)[0]) == pytest.approx((0.0, 1.1), abs=1e-12)
    # The trapezoid of rigid_two_link.py: rate and acceleration are the
    # central differences of the angle and the rate.
    for t in [0.1, 0.5, 0.9]:
        _, ed, edd = m.nominal(t)
        (ea, eda, _), (eb, edb, _) = m.nominal(t - 1e-5), m.nominal(t + 1e-5)
        for i in range(2):
            assert (eb[i] - ea[i]) / 2e-5 == pytest.approx(ed[i], rel=1e-7, abs=1e-9)
            assert (edb[i] - eda[i]) / 2e-5 == pytest.approx(edd[i], rel=1e-6, abs=1e-6)


def test_script_command_line_prints_the_summary(fmu, tmp_path):
    csv = tmp_path / "cl.csv"
    p = subprocess.run(
        [sys.executable, str(EXAMPLE / "closed_loop.py"), str(fmu), "--fidelity", "perturbation", "--csv", str(csv)],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 0, p.stderr
    assert "max |de|" in p.stdout and "wall time" in p.stdout
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert data.shape == (1501, 7)


def test_tabulated_decoupling_matrix_and_feedforward_are_exact_on_the_grid_and_close_between(fmu):
    """exactNominalOutputs = false: Mee/u0 from the linearisation tables (grid 5 ms)
    equal the rigid-link model at grid points and stay within 0.5 % of the peak between."""
    from fmpy import simulate_fmu

    out = ["Mee[1,1]", "Mee[1,2]", "Mee[2,2]", "u0[1]", "u0[2]"]
    res = simulate_fmu(str(fmu), stop_time=1.5, output_interval=0.001, output=out,
                       start_values={"fidelity": 2, "exactNominalOutputs": False})
    model = rigid_two_link.RigidTwoLink(EXAMPLE / "scene.toml")
    peak = [max(abs(model.u0(r["time"])[i]) for r in res) for i in range(2)]
    off_grid = 0.0
    for row in res:
        t = row["time"]
        m, u = model.mee(t), model.u0(t)
        on_grid = abs(t / 0.005 - round(t / 0.005)) < 1e-9
        for i in range(2):
            err = abs(row[f"u0[{i + 1}]"] - u[i])
            if on_grid:
                assert err <= 1e-6 * max(1.0, abs(u[i])), (t, i, row[f"u0[{i + 1}]"], u[i])
            off_grid = max(off_grid, err / peak[i])
        for (i, j) in [(0, 0), (0, 1), (1, 1)]:
            assert row[f"Mee[{i + 1},{j + 1}]"] == pytest.approx(m[i][j], rel=1e-4)
    assert 0.0 < off_grid < 5e-3
