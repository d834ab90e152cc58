"""fmpy tests of the spatial arm's FMUs (examples/arm3d, issue 10): the stiff
variant passes fmpy's validation (the soft scene.toml is validated with every
example in test_ltv_fmu.py); fmpy's own simulate_fmu runs them in every
fidelity (nonlinear, perturbation, ami) from the static start, and the three
fidelities agree on the tip deviation of the first 0.2 s of the open-loop
motion (u = u0(t), du = 0) to first order."""
import pathlib

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
ARM = ROOT / "examples" / "arm3d"


def test_stiff_arm_fmu_passes_fmpy_validation(fmu_factory):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(fmu_factory(ARM / "stiff.toml"))) == []


def test_arm_fmu_runs_in_every_fidelity_under_fmpy_from_the_static_start(fmu_factory):
    from fmpy import simulate_fmu

    fmu = fmu_factory(ARM / "scene.toml")
    out = ["tip.dx", "tip.dy", "tip.dz", "de[2]"]
    runs = {}
    for fid in (1, 2, 3):
        r = simulate_fmu(str(fmu), start_time=0.0, stop_time=0.2, output_interval=1e-3,
                         start_values={"fidelity": fid}, output=out)
        runs[fid] = np.array([[row[k] for k in out] for row in r])
        assert np.all(np.isfinite(runs[fid]))
    # at t = 0 the static sag, not the undeformed state
    assert runs[1][0, 2] < -1e-6 and runs[2][0, 2] < -1e-6
    # perturbation against nonlinear: the tip deviation to 5 % of its peak
    peak = np.abs(runs[1][:, :3]).max()
    assert peak > 1e-5
    assert np.abs(runs[2][:, :3] - runs[1][:, :3]).max() <= 0.05 * peak
    assert np.abs(runs[3][:, :3] - runs[2][:, :3]).max() <= 0.05 * peak
