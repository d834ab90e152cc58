"""The AMI's excitation-only static correction (`modeCorrection = 3
excitation`, the FMU default) on the spatial arm's sampled closed loop
(issue 10), 1.2 s of motion, Kp inside the plant in every fidelity (so that
every run sees the same law) and the scenes' default start: at rest under
gravity with the joints held at e0, δe(0) = 0 in every fidelity (the AMI's
held start holds the reconstructed joints, correction included; module doc
of src/ami/mam.rs).

Claims: the AMI-4 run starts at δe(0) = 0 like the perturbation run; MAM
(Kp inside the plant: the modes plus the actuators' load-dependent Ritz
vectors, integrated) and the excitation correction (σ0 only, δu through the
retained modes) are both stable in the sampled loop, MAM-4 closer to the
nonlinear run; with 4 modes it captures the quasi-static sag that
MDM-4 misses; its error falls with the number of modes (soft). The slides'
stronger claim (within the perturbation–nonlinear difference) is not met,
soft and stiff: strict xfail with the numbers. Figures are printed (pytest -s).
"""
import numpy as np
import pytest

from conftest import ROOT
from test_arm3d_closed_loop import closed_loop, gaps, mm, peaks

EXAMPLE = ROOT / "examples" / "arm3d"
SCENES = {"soft": EXAMPLE / "scene.toml", "stiff": EXAMPLE / "stiff.toml"}
T_END = 1.2


@pytest.fixture(scope="module")
def runs(fmu_factory):
    """runs(variant, fidelity, modes=None, correction="exc") -> 1.2 s closed loop, Kp in the plant."""
    cache = {}

    def get(variant, fidelity, modes=None, correction="exc"):
        key = (variant, fidelity, modes, correction)
        if key not in cache:
            fmu = str(fmu_factory(SCENES[variant]))
            cache[key] = closed_loop.run(fmu, variant, fidelity, modes, correction=correction, kp_in_plant=True,
                                         t_end=T_END, stop_on_failure=True)
        return cache[key]

    return get


def ok(r):
    assert r["failure"] is None, r["failure"]
    return r


def test_mam_and_the_excitation_correction_are_stable_in_the_soft_sampled_loop_and_mam_is_closer(runs):
    """MAM (Kp inside the plant: the n modes plus the actuators' load-dependent
    Ritz vectors, integrated, no feed-through du -> de) and the excitation
    correction both run the 1.2 s; MAM-4 is closer to the nonlinear run on
    every joint and tip axis (it also carries the truncated modes' response
    to du)."""
    nl = ok(runs("soft", "nonlinear"))
    mam, exc = ok(runs("soft", "ami", 4, "mam")), ok(runs("soft", "ami", 4))
    for r in (mam, exc):
        assert np.isfinite(np.array(r["de"])).all() and np.isfinite(np.array(r["tip"])).all()
    (de_m, tip_m), (de_x, tip_x) = gaps(mam, nl), gaps(exc, nl)
    print(f"\nsoft, AMI-4 - NL: MAM {mm(de_m)} mrad, {mm(tip_m)} mm; excitation {mm(de_x)} mrad, {mm(tip_x)} mm")
    assert (de_m < de_x).all() and (tip_m < tip_x).all()


@pytest.mark.parametrize("variant", ["soft", "stiff"])
def test_ami4_excitation_run_starts_with_the_joints_held_like_the_perturbation_run(runs, variant):
    pm, exc = ok(runs(variant, "perturbation")), ok(runs(variant, "ami", 4))
    de0_pm, de0_exc = np.array(pm["de"][0]), np.array(exc["de"][0])
    tip0_pm, tip0_exc = np.array(pm["tip"][0]), np.array(exc["tip"][0])
    print(f"\n{variant}: de(0) PM {mm(de0_pm)}, AMI-4 {mm(de0_exc)} mrad; tip(0) PM {mm(tip0_pm)}, "
          f"AMI-4 {mm(tip0_exc)} mm")
    assert (de0_pm == 0).all()
    assert np.abs(de0_exc).max() <= 1e-15
    assert np.abs(tip0_exc - tip0_pm).max() <= 0.01 * np.abs(tip0_pm).max()


@pytest.mark.parametrize("variant", ["soft", "stiff"])
def test_ami4_excitation_correction_captures_the_sag_that_mdm_misses(runs, variant):
    """Tip error vs the nonlinear run within 12 % of every tip peak (soft: 5.0 %;
    stiff: 11 %, its all-modes floor) and at most a fifth of MDM-4's on every axis."""
    nl, exc, mdm = ok(runs(variant, "nonlinear")), ok(runs(variant, "ami", 4)), ok(runs(variant, "ami", 4, "mdm"))
    de_peak, tip_peak = peaks(nl)
    (de_exc, e_exc), (de_mdm, e_mdm) = gaps(exc, nl), gaps(mdm, nl)
    print(f"\n{variant}, {T_END} s: NL peaks {mm(de_peak)} mrad, {mm(tip_peak)} mm; AMI-4 - NL: excitation "
          f"{mm(de_exc)} mrad, {mm(e_exc)} mm; MDM {mm(de_mdm)} mrad, {mm(e_mdm)} mm")
    assert (tip_peak > 1e-6).all()
    assert (e_exc <= 0.12 * tip_peak).all()
    assert (5 * e_exc <= e_mdm).all()


def test_soft_ami_excitation_error_falls_with_the_number_of_modes(runs):
    """Summed over joints and over tip axes (each the max over time) the error
    against the nonlinear run falls 1 -> 3 -> 4 -> 6 modes, and from 1 to 6
    on every joint and axis (not per axis from 3 to 4: δe2 0.033 -> 0.038 mrad)."""
    nl = ok(runs("soft", "nonlinear"))
    e = {n: gaps(ok(runs("soft", "ami", n)), nl) for n in [1, 3, 4, 6]}
    print("\n" + "; ".join(f"{n} modes: de {mm(d)} mrad, tip {mm(t)} mm" for n, (d, t) in e.items()))
    for part in (0, 1):
        s = [e[n][part].sum() for n in [1, 3, 4, 6]]
        assert s[0] > s[1] > s[2] > s[3], s
        assert (e[6][part] < e[1][part]).all()


@pytest.mark.xfail(strict=True, reason=(
    "slides' claim not met by the excitation correction either (README, 'Is there a 4-DOF model'): soft, 1.2 s, "
    "Kp in plant: AMI-4 - NL 0.075 mrad (de1) and 0.089 mm (tip.dx) against a perturbation-nonlinear difference of "
    "0.003 mrad and 0.005 mm: the truncation of closed-loop modes 5 (de1) and 6 (de2, de3, tip.dz); their response "
    "to du (C~ B du) as a feed-through diverges in the sampled loop (MAM integrates it: MAM-4 reaches the "
    "every-mode floor); every mode is still 0.0104 mrad off "
    "(the adaptive basis's floor at grid 5 ms); stiff (grid 1 ms): 0.0119 mrad and 0.0094 mm at every mode count "
    "against 0.0001 and 0.0001"))
@pytest.mark.parametrize("variant", ["soft", "stiff"])
def test_ami4_excitation_is_within_the_perturbation_nonlinear_difference(runs, variant):
    nl, pm, exc = ok(runs(variant, "nonlinear")), ok(runs(variant, "perturbation")), ok(runs(variant, "ami", 4))
    ref_de, ref_tip = gaps(pm, nl)
    dde, dtip = gaps(exc, nl)
    print(f"\n{variant}: AMI-4 excitation - NL {mm(dde)} mrad, {mm(dtip)} mm; PM - NL {mm(ref_de)} mrad, "
          f"{mm(ref_tip)} mm")
    assert dtip.max() <= ref_tip.max() and dde.max() <= ref_de.max()
