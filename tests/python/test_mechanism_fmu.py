"""fmpy tests of the mechanism FMU (examples/one_link, the spin-up beam):
both fidelities driven by the same script with the same variable names,
compared with the CLI; validation; state save/restore across processes;
divergence of the noGeometric variant reported as fmi2Discard + terminated.

Run as a script (`python test_mechanism_fmu.py save|load FMU FIDELITY BLOB
OUT`) it is the worker of the cross-process state test.
"""
import pathlib
import subprocess
import sys

import numpy as np
import pytest
from fmu_util import Slave, read_simulate_csv, simulate_csv_header

ROOT = pathlib.Path(__file__).resolve().parents[2]
SCENE = ROOT / "examples" / "one_link" / "scene.toml"
H = 0.01
NONLINEAR, PERTURBATION = 1, 2
STIFFENING = {"full": 1, "quasiStatic": 2, "noRotation": 3, "static": 4, "noGeometric": 5}


class Mechanism(Slave):
    """An instantiated, initialised mechanism FMU (fmu_util.Slave) with the
    integer parameters fidelity and stiffening."""

    def __init__(self, fmu_path, fidelity, stiffening="full", logging_on=False):
        super().__init__(fmu_path, stop_time=30.0, logging_on=logging_on,
                         integers={"fidelity": fidelity, "stiffening": STIFFENING[stiffening]},
                         debug_categories=["logSolver"], instance_name="mechanism")

    def step(self, h=H):
        status = self.fmu.doStep(currentCommunicationPoint=self.t, communicationStepSize=h)
        self.t += h
        return status


def drive(fmu, fidelity, n=3000, stiffening="full"):
    """The one script for both fidelities: rows (t, tip.v, tip.dy, dtau[1], omega[1])."""
    m = Mechanism(fmu, fidelity, stiffening)
    try:
        rows = [[0.0, *m.get("tip.v", "tip.dy", "dtau[1]", "omega[1]")]]
        for _ in range(n):
            m.step()
            rows.append([m.t, *m.get("tip.v", "tip.dy", "dtau[1]", "omega[1]")])
        return np.array(rows)
    finally:
        m.close()


def cli(fidelity, out):
    cmd = ["cargo", "run", "--quiet", "--release", "--bin", "flexplant", "--",
           "simulate", str(SCENE), "--fidelity", fidelity, "--out", str(out)]
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    data = read_simulate_csv(out)
    names, units = simulate_csv_header(out)
    assert units[names.index("tip.v")] == "m" and units[names.index("time")] == "s"
    return data["time"], data["tip.v"]


@pytest.fixture(scope="module")
def one_link_fmu(fmu_factory):
    return fmu_factory(SCENE)


def test_one_link_fmu_in_both_fidelities_matches_the_cli(one_link_fmu, tmp_path):
    results = {}
    for name, fid in [("nonlinear", NONLINEAR), ("perturbation", PERTURBATION)]:
        fmu_rows = drive(one_link_fmu, fid)
        t, v = cli(name, tmp_path / f"{name}.csv")
        assert np.allclose(fmu_rows[:, 0], t, atol=1e-9)
        err = np.max(np.abs(fmu_rows[:, 1] - v))
        assert err < 1e-6, f"{name}: FMU tip.v differs from the CLI by {err} m"
        results[name] = fmu_rows
    nl, pt = results["nonlinear"], results["perturbation"]
    # issue 4: 0.5 % in the maximum tip deflection, 2 mm over the history
    mn, mp = np.max(np.abs(nl[:, 1])), np.max(np.abs(pt[:, 1]))
    assert abs(mp - mn) < 0.005 * mn
    assert np.max(np.abs(nl[:, 1] - pt[:, 1])) < 2e-3
    # README: converged max tip deflection 0.574 m; 4 linear-consistent elements 0.578 m
    assert abs(mn - 0.578) < 0.003
    # omega[1]: the first constrained frequency rises from 3.8 to 4.5 rad/s
    assert abs(pt[0, 4] - 3.78) < 0.03 and abs(pt[-1, 4] - 4.51) < 0.05


def test_mechanism_fmu_passes_fmpy_validation(one_link_fmu):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(one_link_fmu)) == []


def test_no_geometric_variant_is_discarded_and_terminated_with_the_reason_logged(one_link_fmu):
    from fmpy.fmi2 import fmi2Discard, fmi2Terminated

    m = Mechanism(one_link_fmu, PERTURBATION, "noGeometric", logging_on=True)
    try:
        with pytest.raises(Exception) as e:
            for _ in range(3000):
                m.step()
        assert "fmi2Discard" in str(e.value) or str(fmi2Discard) in str(e.value)
        assert 8.5 < m.t < 30.0
        status = m.fmu.getBooleanStatus(fmi2Terminated)
        assert status
        text = " ".join(msg for _, _, msg in m.messages)
        assert "negative eigenvalue" in text and "t = " in text, text
        # the initialisation time is reported in the solver log
        assert any("initialisation" in msg for _, cat, msg in m.messages), m.messages
    finally:
        m.close()


@pytest.mark.parametrize("fidelity", [NONLINEAR, PERTURBATION])
def test_serialized_mechanism_state_continues_in_a_fresh_process(one_link_fmu, tmp_path, fidelity):
    blob, a, b = tmp_path / "state.bin", tmp_path / "a.npy", tmp_path / "b.npy"
    for mode, out in [("save", a), ("load", b)]:
        p = subprocess.run([sys.executable, __file__, mode, str(one_link_fmu), str(fidelity), str(blob), str(out)],
                           capture_output=True, text=True, cwd=pathlib.Path(__file__).parent)
        assert p.returncode == 0, p.stderr
    ra, rb = np.load(a), np.load(b)
    if fidelity == PERTURBATION:
        assert np.array_equal(ra, rb)
    else:
        # the restored simulator refreshes its Newton matrix: equal to the
        # Newton tolerance (positions [m] 1e-8, reaction torque [N m] 1e-5)
        err = np.max(np.abs(ra - rb), axis=0)
        assert np.all(err < [1e-8, 1e-8, 1e-8, 1e-5]), err


def worker(mode, fmu, fidelity, blob, out):
    m = Mechanism(fmu, int(fidelity))
    try:
        if mode == "save":
            for _ in range(700):
                m.step()
            state = m.fmu.getFMUstate()
            data = m.fmu.serializeFMUstate(state)
            m.fmu.freeFMUstate(state)
            pathlib.Path(blob).write_bytes(np.array([m.t]).tobytes() + bytes(data))
        else:
            raw = pathlib.Path(blob).read_bytes()
            state = m.fmu.deSerializeFMUstate(raw[8:])
            m.fmu.setFMUstate(state)
            m.fmu.freeFMUstate(state)
            m.t = float(np.frombuffer(raw[:8])[0])
        rows = []
        for _ in range(50):
            m.step()
            rows.append(m.get("tip.v", "tip.x", "tip.dy", "dtau[1]"))
        np.save(out, np.array(rows))
    finally:
        m.close()


if __name__ == "__main__":
    worker(*sys.argv[1:])
