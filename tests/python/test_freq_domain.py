"""The frequency domain along the trajectory (issue 11), checked independently:

- `flexplant linearize` .mat read by scipy.io.loadmat equals the .npz;
- the `flexplant bode` CSV equals python-control's frequency response of the
  exported matrices (1e-9 relative in magnitude and phase), its margins
  control.stability_margins on the same loop;
- `flexplant modes --kp/--free` are the eigenvalues of the exported matrices,
  the closed-loop joint modes near sqrt(Kp/Mee);
- the PID with an additional pole, predicted unstable by its margins and the
  sampled closed loop, diverges in every fidelity of the FMU, and at rest in
  the final configuration grows at the predicted rate (within 10 %); the
  stable PID settles.
"""
import csv
import pathlib
import subprocess
import sys

import control
import numpy as np
import pytest
import scipy.io
import scipy.linalg

ROOT = pathlib.Path(__file__).resolve().parents[2]
SCENE = ROOT / "examples" / "two_link_planar" / "scene.toml"
EX = ROOT / "examples" / "two_link_planar"
sys.path.insert(0, str(EX))
import instability  # noqa: E402


def flexplant(*args):
    cmd = ["cargo", "run", "--quiet", "--release", "--bin", "flexplant", "--", *map(str, args)]
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    assert p.returncode == 0, f"{cmd}:\n{p.stdout}\n{p.stderr}"
    return p.stdout


@pytest.fixture(scope="module")
def export(tmp_path_factory):
    d = tmp_path_factory.mktemp("linearize")
    flexplant("linearize", SCENE, "--out", d / "two.npz")
    flexplant("linearize", SCENE, "--out", d / "two.mat")
    return d


def read_csv(path):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return rows


def test_mat_file_read_by_scipy_holds_the_values_of_the_npz(export):
    npz = np.load(export / "two.npz")
    mat = scipy.io.loadmat(export / "two.mat")
    assert len(npz.files) > 20
    for name in npz.files:
        if name == "names.json":
            continue
        a = npz[name]
        b = mat[name]
        assert b.size == a.size, name
        np.testing.assert_array_equal(b.reshape(a.shape), a, err_msg=name)
    names = [s.strip() for s in mat["output_names"]]
    assert names == ["de[1]", "de[2]", "tip.dx", "tip.dy", "elbow.dx", "elbow.dy"]
    import json
    meta = json.loads(bytes(npz["names.json"]).decode())
    assert [o["name"] for o in meta["outputs"]] == names
    assert len(meta["dofs"]) == npz["M0"].shape[1] and meta["stiffening"] == "full"


def frozen_loop(npz, i, controller_file, omega):
    """L(jw) = H(jw) P(jw) of the shoulder loop at grid index i, from the
    exported matrices with python-control (plant) and the controller law."""
    M, C, K = npz["M"][i], npz["C"][i], npz["K"][i]
    n = M.shape[0]
    Mi = np.linalg.inv(M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Mi @ K, -Mi @ C]])
    b = npz["Bu"] @ npz["Mee0"][i][:, 0]
    B = np.concatenate([np.zeros(n), Mi @ b])[:, None]
    Cy = np.concatenate([npz["Cy"][i][0], np.zeros(n)])[None, :]
    p = control.frequency_response(control.ss(A, B, Cy, 0.0), omega).complex.ravel()
    # the same plant in a balanced realization: the spread of the two is
    # python-control's own round-off (near the antiresonances the first-order
    # form loses digits: up to ~1e-9 relative where |P| is 40 dB below its
    # backbone)
    Ab, (sc, _) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
    pb = control.frequency_response(control.ss(Ab, B / sc[:, None], Cy * sc[None, :], 0.0),
                                    omega).complex.ravel()
    p, pb = np.asarray(p), np.asarray(pb)
    spread = np.abs(pb - p) / np.abs(p)
    c = instability.Controller(controller_file, 2, 1e-3)
    h = c.h
    zinv = control.tf([1.0], [1.0, 0.0], h)  # z^-1 as a discrete transfer function
    one = control.tf([1.0], [1.0], h)
    hd = c.kp * one + c.ki * h * control.feedback(one, -zinv) + c.kd / h * (one - zinv)
    if c.a:
        hd = hd * (1.0 - c.a) * control.feedback(one, -c.a * zinv)
    hz = np.asarray(control.frequency_response(hd, omega).complex).ravel()
    s = 1j * omega
    hold = (1.0 - np.exp(-s * h)) / (s * h)
    return hz * hold * p, p, spread


@pytest.mark.parametrize("controller", ["controller_pid.toml", "controller_pid_pole.toml"])
def test_bode_csv_equals_python_control_on_the_exported_matrices(export, tmp_path, controller):
    npz = np.load(export / "two.npz")
    t = npz["t"]
    out = tmp_path / "bode"
    # at the first and last exported grid times (the tables end two grid
    # points after the motion has come to rest)
    flexplant("bode", SCENE, "--controller", EX / controller, "--out", out, "--no-plot",
              "--omega-max", 3000, "--time", repr(float(t[0])), repr(float(t[-1])))
    for i in (0, len(t) - 1):
        tag = f"{t[i]:g}".replace(".", "p")
        rows = read_csv(out / f"bode_t{tag}.csv")
        omega = np.array([float(r["omega"]) for r in rows])
        loop, plant, spread = frozen_loop(npz, i, EX / controller, omega)
        # 1e-9 relative, or python-control's own round-off where it is larger
        tol = np.maximum(1e-9, 10.0 * spread)
        # the reference is loose (python-control's spread above 1e-10) on a few
        # per cent of the frequencies only; which ones depends on the exported
        # matrices' last bits (3.2 % since the one-LU fold moved the tables by
        # ~1e-13 relative, below 3 % before)
        assert np.mean(tol > 1e-9) < 0.05, np.mean(tol > 1e-9)
        for name, ref in (("plant", plant), ("loop", loop)):
            mag = np.array([float(r[f"{name}_mag"]) for r in rows])
            ph = np.array([float(r[f"{name}_phase_deg"]) for r in rows])
            rel = np.abs(mag - np.abs(ref)) / np.abs(ref)
            assert np.all(rel <= tol), f"{name} t={t[i]}: {np.max(rel / tol)}"
            dph = np.radians((ph - np.degrees(np.angle(ref)) + 180.0) % 360.0 - 180.0)
            assert np.all(np.abs(dph) <= tol), f"{name} t={t[i]}: {np.max(np.abs(dph) / tol)}"
        # margins: control.stability_margins on the same loop (frequency data)
        gm, pm, sm, wpc, wgc, wms = control.stability_margins(
            (np.abs(loop), np.degrees(np.angle(loop)), omega), returnall=True)
        mrows = [r for r in read_csv(out / "margins.csv") if float(r["time"]) == t[i]]
        ours_gc = sorted((float(r["omega"]), float(r["phase_margin_deg"])) for r in mrows if r["kind"] == "gain")
        ours_pc = sorted((float(r["omega"]), float(r["gain_margin"])) for r in mrows if r["kind"] == "phase")
        assert len(ours_gc) == len(wgc), (ours_gc, wgc)
        for (w, p), w2, p2 in zip(ours_gc, wgc, pm):
            assert abs(w - w2) <= 1e-5 * w, (w, w2)
            assert abs((p - p2 + 180.0) % 360.0 - 180.0) <= 1e-3, (p, p2)
        assert len(ours_pc) == len(wpc), (ours_pc, wpc)
        for (w, g), w2, g2 in zip(ours_pc, wpc, gm):
            assert abs(w - w2) <= 1e-5 * w and abs(g - g2) <= 1e-4 * g, (w, w2, g, g2)


def close_sq(omega, lam, lam_max):
    """omega [rad/s] (signed) against eigenvalues lam = omega^2 within 1e-12 of the largest."""
    sq = np.sign(omega) * omega ** 2
    assert np.all(np.abs(sq - lam) <= 1e-12 * lam_max + 1e-12 * np.abs(lam)), (omega, np.sqrt(np.abs(lam)))


def test_closed_loop_frequencies_with_kp_are_eigenvalues_of_the_exported_matrices(export, tmp_path):
    npz = np.load(export / "two.npz")
    mee = npz["Mee0"][0]
    wb = 12.0
    kp = wb * wb * np.diag(mee)  # unit-inertia Kp = wb^2 on the diagonal
    out = tmp_path / "modes_kp.csv"
    flexplant("modes", SCENE, "--kp", ",".join(repr(float(k)) for k in kp), "--out", out)
    rows = read_csv(out)
    free_out = tmp_path / "modes_free.csv"
    flexplant("modes", SCENE, "--free", "--out", free_out)
    free = read_csv(free_out)
    assert len(rows) == len(npz["t"])
    kind = npz["dof_kind"]
    act = npz["actuated_dof"].astype(int)
    for i in (0, len(rows) // 2, len(rows) - 1):
        Ks = npz["K0"][i].copy()
        Ks[act, act] += kp
        Ks = 0.5 * (Ks + Ks.T)
        Ms = 0.5 * (npz["M0"][i] + npz["M0"][i].T)
        lam = scipy.linalg.eigh(Ks, Ms, eigvals_only=True)
        ours = np.array([float(rows[i][f"omega[{k}]"]) for k in range(1, 7)])
        # a backward-stable symmetric eigensolver: |d omega^2| <~ eps * cond * max omega^2
        close_sq(ours, lam[:6], lam[-1])
        # the two lowest are the joint modes of the rigid arm on Kp: sqrt(eig(Mee^-1 Kp))
        rigid = np.sqrt(np.sort(np.linalg.eigvals(np.linalg.solve(npz["Mee0"][i], np.diag(kp))).real))
        np.testing.assert_allclose(ours[:2], rigid, rtol=0.05)
        if i == 0:
            np.testing.assert_allclose(ours[0], wb, rtol=0.3)
        # joints free: all DOFs, rigid joint modes at 0 at rest
        lam_f = scipy.linalg.eigh(0.5 * (npz["K0"][i] + npz["K0"][i].T), Ms, eigvals_only=True)
        of = np.array([float(free[i][f"omega[{k}]"]) for k in range(1, 7)])
        close_sq(of[2:], lam_f[2:6], lam_f[-1])
        if i in (0, len(rows) - 1):
            assert np.all(np.abs(of[:2]) < 1e-6 * of[2]), of
    # joints locked: only flexible DOFs
    locked = tmp_path / "modes_locked.csv"
    flexplant("modes", SCENE, "--out", locked)
    lk = read_csv(locked)
    f = kind == 1
    lam_l = scipy.linalg.eigh(0.5 * (npz["K0"][0] + npz["K0"][0].T)[np.ix_(f, f)],
                              0.5 * (npz["M0"][0] + npz["M0"][0].T)[np.ix_(f, f)], eigvals_only=True)
    np.testing.assert_allclose(float(lk[0]["omega[1]"]), np.sqrt(lam_l[0]), rtol=1e-9)


@pytest.fixture(scope="module")
def two_link_fmu(tmp_path_factory, fmu_factory):
    """The two-link FMU with tables over [0, 2.2] s (rest after the motion)."""
    d = tmp_path_factory.mktemp("two_link_22")
    text = SCENE.read_text().replace("t_end = 1.5 ", "t_end = 2.2 ")
    assert "t_end = 2.2" in text
    (d / "scene.toml").write_text(text)
    return fmu_factory(d / "scene.toml")


@pytest.fixture(scope="module")
def prediction(tmp_path_factory):
    out = tmp_path_factory.mktemp("bode_pred")
    text = flexplant("bode", SCENE, "--controller", EX / "controller_pid_pole.toml",
                     "--time", 0, 1.5, "--out", out, "--no-plot")
    rows = read_csv(out / "margins.csv")
    pm = {t: [float(r["phase_margin_deg"]) for r in rows if r["kind"] == "gain" and float(r["time"]) == t]
          for t in (0.0, 1.5)}
    rate = {float(r["time"]): float(r["growth_rate"]) for r in rows if r["kind"] == "sampled"}
    return text, pm, rate


def test_margins_of_the_pid_with_a_pole_predict_instability_confirmed_by_the_sampled_loop(prediction):
    text, pm, rate = prediction
    assert "predicted UNSTABLE" in text
    for t in (0.0, 1.5):
        assert min(pm[t]) < 0.0, pm
        assert rate[t] > 0.0, rate


@pytest.mark.parametrize("fidelity", ["perturbation", "nonlinear", "ami"])
def test_pid_with_a_pole_diverges_in_every_fidelity_at_the_predicted_rate(two_link_fmu, prediction, fidelity):
    _, _, rate = prediction
    ctrl, stable = EX / "controller_pid_pole.toml", EX / "controller_pid.toml"
    # from t = 0: the loop diverges during the motion
    r = instability.run(two_link_fmu, ctrl, fidelity, t_end=2.2, max_step=1e-4)
    de = np.array(r["de"])
    assert r["stopped"] is not None or np.max(np.abs(de)) > 0.1, (fidelity, r["stopped"], np.max(np.abs(de)))
    # at rest in the final configuration: stable PID until 1.2 s, then the pole controller
    r = instability.run(two_link_fmu, ctrl, fidelity, switch=1.2, stable=stable, t_end=2.2, max_step=1e-4)
    sim, nw = instability.growth_rate(r["t"], [d[0] for d in r["de"]], 1.35)
    assert nw >= 10, nw
    assert abs(sim - rate[1.5]) <= 0.1 * rate[1.5], (fidelity, sim, rate[1.5])
    print(f"{fidelity}: simulated growth rate {sim:.3f} 1/s, predicted {rate[1.5]:.3f} 1/s")


def test_stable_pid_settles_and_its_margins_are_positive(two_link_fmu, tmp_path):
    out = tmp_path / "bode"
    text = flexplant("bode", SCENE, "--controller", EX / "controller_pid.toml", "--out", out, "--no-plot")
    assert "margins positive" in text and "UNSTABLE" not in text
    r = instability.run(two_link_fmu, EX / "controller_pid.toml", "perturbation", t_end=2.2, max_step=1e-3)
    assert r["stopped"] is None
    de = np.abs(np.array(r["de"]))
    assert de.max() < 5e-3 and de[-1].max() < 1e-4, (de.max(), de[-1])
