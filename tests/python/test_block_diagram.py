"""The FMUs as a block-diagram importer sees them (issue 14): the
ModelStructure read back by fmpy states the true dependencies (no output
depends directly on an input at a communication point; in Initialization
Mode only dtau depends on the inputs) and the FMU behaves so; sigma[j]
inputs only with `[fmu] sigma_inputs = true`, so `simulate_fmu` with the
du inputs warns about no missing input; units, display units, bounds
(refused outside), enumeration items in the descriptions; header fields;
the GUID does not depend on the build time.
"""
import os
import pathlib
import subprocess
import zipfile

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu
from fmu_util import Slave

ROOT = pathlib.Path(__file__).resolve().parents[2]
EXAMPLES = {
    "one_link": ROOT / "examples" / "one_link" / "scene.toml",
    "two_link": ROOT / "examples" / "two_link_planar" / "scene.toml",
    "ltv": ROOT / "examples" / "ltv_oscillator" / "scene.toml",
}


@pytest.fixture(scope="module")
def fmus(fmu_factory):
    return {k: fmu_factory(v) for k, v in EXAMPLES.items()}


@pytest.fixture(scope="module")
def two_link_sigma(tmp_path_factory, fmu_factory):
    """The two-link scene with `[fmu] sigma_inputs = true` (data files beside it)."""
    d = tmp_path_factory.mktemp("sigma")
    src = EXAMPLES["two_link"].parent
    for f in src.iterdir():
        if f.is_file():
            (d / f.name).write_bytes(f.read_bytes())
    text = (src / "scene.toml").read_text()
    assert text.count("\n[fmu]\n") == 1  # the example's tunable parameters
    (d / "scene.toml").write_text(text.replace("\n[fmu]\n", "\n[fmu]\nsigma_inputs = true\n"))
    return fmu_factory(d / "scene.toml")


def names(vs):
    return [v.name for v in vs]


@pytest.mark.parametrize("case", list(EXAMPLES))
def test_no_output_depends_directly_on_an_input(fmus, case):
    md = read_model_description(fmus[case])
    assert md.outputs, case
    for o in md.outputs:
        # dependencies="" (not omitted: fmpy gives None for an omitted list)
        assert o.dependencies == [], (case, o.variable.name, o.dependencies)
    assert validate_fmu(str(fmus[case])) == []


def test_initial_unknowns_depend_on_inputs_only_for_dtau(fmus, two_link_sigma):
    for fmu in (fmus["two_link"], two_link_sigma):
        md = read_model_description(fmu)
        inputs = {v.name for v in md.modelVariables if v.causality == "input"}
        params = {v.name for v in md.modelVariables if v.causality == "parameter"}
        seen = set()
        for u in md.initialUnknowns:
            deps = set(names(u.dependencies))
            name = u.variable.name
            assert deps - inputs <= params, name
            if name.startswith("dtau["):
                assert inputs <= deps, (name, inputs - deps)
                seen.add(name)
            else:
                assert not deps & inputs, (name, deps & inputs)
        assert seen == {"dtau[1]", "dtau[2]"}
    md = read_model_description(fmus["ltv"])
    assert all(u.dependencies == [] for u in md.initialUnknowns)


def test_the_fmu_behaves_as_its_dependencies_say(fmus):
    """dtau[1] = du[1] - Kp de[1] in Initialization Mode (de = 0: dtau = du),
    but after fmi2DoStep setting du changes no output until the next step."""
    fmu = fmus["two_link"]
    m = Slave(fmu, stop_time=1.0)
    try:
        m.fmu.reset()
        m.fmu.setupExperiment(startTime=0.0, stopTime=1.0)
        m.fmu.enterInitializationMode()
        m.set(**{"du[1]": 0.0})
        tip0, dtau0 = m.get("tip.x", "dtau[1]")
        m.set(**{"du[1]": 3.0})
        tip1, dtau1 = m.get("tip.x", "dtau[1]")
        assert dtau1 - dtau0 == pytest.approx(3.0, abs=1e-12)
        assert tip1 == tip0
        m.fmu.exitInitializationMode()
        m.step(0.01)
        outs = [o.variable.name for o in m.md.outputs]
        before = m.get(*outs)
        m.set(**{"du[1]": -5.0, "du[2]": 2.0})
        assert m.get(*outs) == before
        m.step(0.01)
        assert m.get(*outs) != before
    finally:
        m.close()


def test_sigma_inputs_only_when_the_scene_asks(fmus, two_link_sigma):
    plain = read_model_description(fmus["two_link"])
    assert [v.name for v in plain.modelVariables if v.causality == "input"] == ["du[1]", "du[2]"]
    md = read_model_description(two_link_sigma)
    sig = [v for v in md.modelVariables if v.name.startswith("sigma[")]
    assert len(sig) >= 2 and {v.unit for v in sig} <= {"N", "N.m"}
    assert validate_fmu(str(two_link_sigma)) == []


def simulate_output(fmu, capfd):
    t = np.arange(0.0, 0.2001, 0.01)
    signals = np.array([(x, 0.1, -0.1) for x in t], dtype=[("time", float), ("du[1]", float), ("du[2]", float)])
    r = simulate_fmu(str(fmu), stop_time=0.2, output_interval=0.01, input=signals)
    out = capfd.readouterr()
    return r, out.out + out.err


def test_simulate_fmu_with_the_du_inputs_warns_about_nothing(fmus, two_link_sigma, capfd):
    r, text = simulate_output(fmus["two_link"], capfd)
    assert "Warning" not in text and "sigma" not in text, text
    assert np.all(np.isfinite(r["tip.dx"])) and len(r) == 21
    # the same script on an FMU with sigma inputs does warn: the check can fail
    _, text = simulate_output(two_link_sigma, capfd)
    assert 'missing input for variable "sigma[1]"' in text
    for case in ("one_link", "ltv"):
        r = simulate_fmu(str(fmus[case]), stop_time=0.1)
        text = capfd.readouterr()
        assert "Warning" not in text.out + text.err


def test_units_display_units_and_enumeration_items(fmus):
    md = read_model_description(fmus["two_link"])
    var = {v.name: v for v in md.modelVariables}
    for v in md.modelVariables:
        if v.type == "Real":
            assert v.unit, v.name
    assert var["Kp[1]"].unit == "N.m/rad"
    units = {u.name: u for u in md.unitDefinitions}
    b = units["N.m/rad"].baseUnit
    assert (b.kg, b.m, b.s, b.rad) == (1, 2, -2, -1)
    assert var["omega[1]"].unit == "rad/s" and var["omega[1]"].displayUnit == "Hz"
    hz = {d.name: d.factor for d in units["rad/s"].displayUnits}["Hz"]
    assert hz * 2 * np.pi == pytest.approx(1.0, rel=1e-15)
    # every item of every enumeration, with its number, in the variable's description
    types = {t.name: t for t in md.typeDefinitions}
    for v in md.modelVariables:
        if v.type == "Enumeration":
            for item in types[v.declaredType.name].items:
                assert f"{item.value} {item.name}" in v.description, (v.name, item.name)
    assert "2 perturbation (default" in var["fidelity"].description
    assert "3 excitation (default" in var["modeCorrection"].description


def test_bounds_are_declared_and_refused_outside(fmus):
    md = read_model_description(fmus["two_link"])
    var = {v.name: v for v in md.modelVariables}
    n_dofs = int(var["modes"].max)
    assert int(var["modes"].min) == 1
    assert float(var["rhoInf"].min) == 0.0 and float(var["rhoInf"].max) == 1.0
    assert float(var["Kp[1]"].min) == 0.0
    m = Slave(fmus["two_link"], stop_time=1.0)
    try:
        m.fmu.reset()
        m.fmu.setupExperiment(startTime=0.0, stopTime=1.0)
        m.fmu.enterInitializationMode()
        with pytest.raises(FMICallException):
            m.fmu.setInteger([m.vr["modes"]], [n_dofs + 1])
        want = f"modes = {n_dofs + 1} is above its maximum {n_dofs}"
        assert any(want in msg for _, _, msg in m.messages), m.messages
    finally:
        m.close()


def test_newton_tolerance_is_a_unitless_tunable_parameter_refused_outside_its_range(fmus):
    md = read_model_description(fmus["two_link"])
    v = {v.name: v for v in md.modelVariables}["newtonTolerance"]
    assert (v.causality, v.variability, v.type, v.unit) == ("parameter", "tunable", "Real", "1")
    assert float(v.start) == 1e-9 and float(v.min) == 0.0 and float(v.max) == 1e-2
    for bad in [0.0, 0.05]:
        m = Slave(fmus["two_link"], stop_time=1.0)
        try:
            m.fmu.reset()
            m.fmu.setupExperiment(startTime=0.0, stopTime=1.0)
            m.fmu.enterInitializationMode()
            with pytest.raises(FMICallException):
                m.fmu.setReal([m.vr["newtonTolerance"]], [bad])
            assert any("newtonTolerance" in msg for _, _, msg in m.messages), m.messages
        finally:
            m.close()


def build(scene, out, env):
    p = subprocess.run(
        ["cargo", "run", "--quiet", "--release", "-p", "fmu-build", "--", str(scene), "-o", str(out)],
        cwd=ROOT, capture_output=True, text=True, env={**os.environ, **env},
    )
    assert p.returncode == 0, p.stderr
    with zipfile.ZipFile(out) as z:
        return z.read("modelDescription.xml").decode()


def test_header_fields_and_a_guid_independent_of_the_build_time(fmus, tmp_path):
    md = read_model_description(fmus["ltv"])
    assert md.author == "flexplant" and md.version and md.license
    env = {k: v for k, v in os.environ.items() if k != "SOURCE_DATE_EPOCH"}
    a = build(EXAMPLES["ltv"], tmp_path / "a.fmu", {})
    b = build(EXAMPLES["ltv"], tmp_path / "b.fmu", {"SOURCE_DATE_EPOCH": "1700000000"})
    if "SOURCE_DATE_EPOCH" not in env and "SOURCE_DATE_EPOCH" not in os.environ:
        assert "generationDateAndTime" not in a
    assert 'generationDateAndTime="2023-11-14T22:13:20Z"' in b
    guid = lambda x: x.split('guid="')[1].split('"')[0]
    assert guid(a) == guid(b) == read_model_description(fmus["ltv"]).guid
