"""The spatial two-link arm's closed loop (issue 10, slides 20–23) through fmpy
with examples/arm3d/closed_loop.py, soft and stiff, every fidelity.

Claims (slides 20–23): the perturbation method's joint deviations δe_i and
tip deviations agree with the nonlinear run's within 5 % of their maxima;
the AMI with 4 modes and Kp inside the plant agrees with the nonlinear run
within the perturbation–nonlinear difference; the AMI error falls with the
number of modes. Figures are printed (pytest -s).
"""
import importlib.util

import numpy as np
import pytest

from conftest import ROOT

EXAMPLE = ROOT / "examples" / "arm3d"


def _load(name):
    spec = importlib.util.spec_from_file_location(f"arm3d_{name}", EXAMPLE / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


closed_loop = _load("closed_loop")
SCENES = {"soft": EXAMPLE / "scene.toml", "stiff": EXAMPLE / "stiff.toml"}


@pytest.fixture(scope="module")
def fmus(fmu_factory):
    return {v: str(fmu_factory(s)) for v, s in SCENES.items()}


@pytest.fixture(scope="module")
def runs(fmus):
    """runs(variant, fidelity, modes=None, kp_in_plant=None, correction="mdm") -> closed-loop result
    (computed once per module; kp_in_plant None: closed_loop.py's default, for ami only; correction:
    the AMI output, MDM here: the excitation correction is tests/python/test_arm3d_ami_excitation.py)."""
    cache = {}

    def get(variant, fidelity, modes=None, kp_in_plant=None, correction="mdm"):
        key = (variant, fidelity, modes, kp_in_plant, correction)
        if key not in cache:
            fmu = fmus[variant]
            cache[key] = closed_loop.run(fmu, variant, fidelity, modes, correction=correction, kp_in_plant=kp_in_plant,
                                         stop_on_failure=True)
        r = cache[key]
        assert r["failure"] is None, f"{variant} {fidelity} {modes}: {r['failure']}"
        return r

    return get


def peaks(r):
    """(max |δe_i| per joint [rad], max |tip deviation| per axis [m])."""
    return np.abs(np.array(r["de"])).max(axis=0), np.abs(np.array(r["tip"])).max(axis=0)


def gaps(a, b):
    """(max |δe_a − δe_b| per joint [rad], max |tip_a − tip_b| per axis [m])."""
    assert a["t"] == b["t"]
    return (np.abs(np.array(a["de"]) - np.array(b["de"])).max(axis=0),
            np.abs(np.array(a["tip"]) - np.array(b["tip"])).max(axis=0))


def mm(x):
    return "[" + ", ".join(f"{1e3 * v:.4f}" for v in x) + "]"


@pytest.mark.parametrize("variant", ["soft", "stiff"])
def test_perturbation_agrees_with_nonlinear_within_5_percent_of_each_peak(runs, variant):
    nl, pm = runs(variant, "nonlinear"), runs(variant, "perturbation")
    de_peak, tip_peak = peaks(nl)
    dde, dtip = gaps(pm, nl)
    print(f"\n{variant}: nonlinear peaks |δe_i| {mm(de_peak)} mrad, |tip dx, dy, dz| {mm(tip_peak)} mm; "
          f"perturbation − nonlinear: {mm(dde)} mrad, {mm(dtip)} mm "
          f"({', '.join(f'{100 * x:.2f}' for x in np.r_[dde / de_peak, dtip / tip_peak])} %)")
    # the deviations are real: the flexible arm under the rigid feedforward
    assert (de_peak > 1e-6).all() and (tip_peak > 1e-6).all()
    assert (dde <= 0.05 * de_peak).all()
    assert (dtip <= 0.05 * tip_peak).all()


@pytest.fixture(scope="module")
def ami_errors(runs, fmus):
    """ami_errors(variant) -> {modes: max tip error per axis [m]} of the AMI (MDM,
    Kp inside the plant) against the perturbation run with the same Kp inside
    the plant (the same sampled loop: the AMI's reduction error alone), for
    1, 4, 12 and all modes."""
    from fmpy import read_model_description

    def get(variant):
        pm = runs(variant, "perturbation", kp_in_plant=True)
        md = read_model_description(fmus[variant])
        ndof = int(next(v for v in md.modelVariables if v.name == "modes").max)
        errs = {n: gaps(runs(variant, "ami", n), pm)[1] for n in [1, 4, 12, ndof]}
        print(f"\n{variant}: AMI (MDM) max tip error [dx, dy, dz] vs perturbation (Kp in plant) by modes: "
              + ", ".join(f"{n}: {mm(e)} mm" for n, e in errs.items()))
        return errs, peaks(pm)[1]

    return get


@pytest.mark.parametrize("variant", ["soft", "stiff"])
def test_ami_error_falls_with_the_number_of_modes(ami_errors, variant):
    """The tip error summed over the three axes (each the max over time) falls
    from 1 to 4 to 12 modes, and from 4 to 12 on every axis. Per axis it does
    not fall from 1 to 4 everywhere: the stiff arm's tip.dz error is the whole
    quasi-static sag for 1 to 4 modes (0.117 mm at 1, 0.124 mm at 4)."""
    errs, _ = ami_errors(variant)
    e = [x.sum() for x in errs.values()]
    assert e[0] > e[1] > e[2]
    assert (errs[12] < errs[4]).all()


@pytest.mark.parametrize("variant", ["soft", pytest.param("stiff", marks=pytest.mark.xfail(strict=True, reason=(
    "stiff: all 23 modes differ from the perturbation run by more than 5 % of the 0.133 mm peak also with the "
    "undeformed start (6.4, 7.9, 8.2 um at grid 1 ms, 0.1 mm at 0.5 ms, independent of maxStep): not the static "
    "start (the AMI's static start solves the Galerkin problem T'K0T z = T'r since arm-core, soft: all modes within "
    "0.010 mm); README, main job")))])
def test_ami_with_every_mode_is_the_perturbation_method(ami_errors, variant):
    """With the full modal basis the AMI reduction is exact: within 5 % of the
    perturbation run's peak tip deviation on every axis."""
    errs, peak = ami_errors(variant)
    assert (list(errs.values())[-1] <= 0.05 * peak).all()


@pytest.mark.xfail(strict=True, reason="issue 10 claim not met: the AMI with 4 modes (MDM, Kp inside the plant) "
                                       "misses the quasi-static gravity sag along the path, which lies in the 6th closed-loop "
                                       "mode (92 % of its energy; soft: 2.57 mm tip.dz error against a 0.005 mm "
                                       "perturbation-nonlinear difference, stiff 0.124 against 0.0001 mm); MAM and the "
                                       "excitation correction: test_arm3d_ami_excitation.py "
                                       "(README, main job)")
@pytest.mark.parametrize("variant", ["soft", "stiff"])
def test_ami_4_modes_with_kp_in_plant_is_within_the_perturbation_nonlinear_difference(runs, variant):
    nl, pm, ami = runs(variant, "nonlinear"), runs(variant, "perturbation"), runs(variant, "ami", 4)
    ref_de, ref_tip = gaps(pm, nl)
    dde, dtip = gaps(ami, nl)
    print(f"\n{variant}: AMI-4 − nonlinear {mm(dde)} mrad, {mm(dtip)} mm; perturbation − nonlinear "
          f"{mm(ref_de)} mrad, {mm(ref_tip)} mm")
    assert dtip.max() <= ref_tip.max() and dde.max() <= ref_de.max()


@pytest.mark.parametrize("variant", ["soft", "stiff"])
def test_loop_with_the_fmu_default_max_step_is_stable_and_converged(runs, fmus, variant):
    """An importer that sets nothing (maxStep = the scene's [simulation]
    max_step = h/4) gets the stable loop, within 0.5 % of each peak of the
    run at maxStep = h/16 (one step per sample, maxStep = h, diverges)."""
    h = closed_loop.VARIANTS[variant][1]
    default = closed_loop.run(fmus[variant], variant, "perturbation", max_step="fmu", stop_on_failure=True)
    fine = closed_loop.run(fmus[variant], variant, "perturbation", max_step=h / 16, stop_on_failure=True)
    assert default["failure"] is None and fine["failure"] is None
    de_peak, tip_peak = peaks(fine)
    dde, dtip = gaps(default, fine)
    print(f"\n{variant}: default maxStep − h/16: {mm(dde)} mrad, {mm(dtip)} mm "
          f"({', '.join(f'{100 * x:.3f}' for x in np.r_[dde / de_peak, dtip / tip_peak])} %)")
    assert (dde <= 5e-3 * de_peak).all() and (dtip <= 5e-3 * tip_peak).all()
    one = closed_loop.run(fmus[variant], variant, "perturbation", max_step=h, t_end=0.1, stop_on_failure=True)
    assert one["failure"] is not None or np.abs(np.array(one["de"])).max() > 100 * de_peak.max(), \
        "one step per sample was expected to diverge (README: why maxStep = h/4)"
