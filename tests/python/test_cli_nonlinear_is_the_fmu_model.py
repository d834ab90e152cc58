"""`flexplant simulate --fidelity nonlinear` is the FMU's nonlinear fidelity
(issue 13 item 11): the actuated joints get the feedforward u0(t) + du with
du = 0, prescribed joints are prescribed. For every example mechanism the
CLI history equals the FMU's driven by fmpy with the same step, and the
two-link arm's tip arrives at the nominal end point B = (0, 1.1) m (the
inverse kinematics of the scene), where a run without feedforward leaves it
at A = (0.8, 0) m.
"""
import pathlib
import subprocess

import numpy as np
import pytest
from fmu_util import Slave, read_simulate_csv

ROOT = pathlib.Path(__file__).resolve().parents[2]
EXAMPLES = {
    "two_link_planar": (0.001, 1.5, ["tip", "elbow"]),
    "one_link": (0.01, 30.0, ["tip"]),
}
NONLINEAR = 1


def cli(scene, out):
    cmd = ["cargo", "run", "--quiet", "--release", "--bin", "flexplant", "--",
           "simulate", str(scene), "--fidelity", "nonlinear", "--quiet", "--out", str(out)]
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    return read_simulate_csv(out)


@pytest.mark.parametrize("example", sorted(EXAMPLES))
def test_cli_nonlinear_run_equals_the_fmu_nonlinear_fidelity(fmu_factory, tmp_path, example):
    h, t_end, points = EXAMPLES[example]
    scene = ROOT / "examples" / example / "scene.toml"
    data = cli(scene, tmp_path / "cli.csv")
    n = round(t_end / h)
    m = Slave(fmu_factory(scene), stop_time=t_end, integers={"fidelity": NONLINEAR},
              start={"maxStep": h})
    names = [f"{p}.{c}" for p in points for c in ("x", "y", "v")]
    joints = [v.name for v in m.md.modelVariables if v.name.startswith("de[")]
    try:
        rows = [m.get(*names)]
        for k in range(1, n + 1):
            # an importer's steps t += h, the last one to t_end (the CLI's)
            m.step(h if k < n else t_end - m.t)
            rows.append(m.get(*names))
        tau_end = [sum(m.get(f"dtau[{i + 1}]")) for i in range(len(joints))]
        u0_end = [sum(m.get(f"u0[{i + 1}]")) for i in range(len(joints))] if "u0[1]" in m.vr else None
    finally:
        m.close()
    rows = np.array(rows)
    assert len(data) == n + 1
    for k, name in enumerate(names):
        err = np.max(np.abs(rows[:, k] - data[name]))
        assert err <= 1e-12, f"{example}: {name} of the CLI differs from the FMU by {err} m"
    if u0_end is not None:
        # tau[i] of an actuated joint is the applied u0 + du (du = 0)
        for i in range(len(joints)):
            assert abs(data[f"tau[{i + 1}]"][-1] - (u0_end[i] + tau_end[i])) < 1e-9
    if example == "two_link_planar":
        x, y = data["tip.x"][-1], data["tip.y"][-1]
        assert np.hypot(x - 0.0, y - 1.1) < 1e-3, (x, y)
