"""Tunable physics through fmpy (issue 14): the two-link example exposes the
payload mass, the links' EI and damping as fixed parameters. Setting the
payload mass gives the FMU of the scene file edited to that mass (u0 and the
closed-loop response, to round-off), values outside the range are refused
with fmi2Error naming the bound, a set after initialisation is refused, and
fmpy validates the FMU.
"""
import pathlib
import shutil

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu
from fmu_util import Slave, callbacks, release

ROOT = pathlib.Path(__file__).resolve().parents[2]
SCENE = ROOT / "examples" / "two_link_planar" / "scene.toml"
PAYLOAD = 'node = "tip"                  # payload\nm = 0.5 '


@pytest.fixture(scope="module")
def fmus(tmp_path_factory, fmu_factory):
    """The example's FMU and the FMU of the scene edited to a 0.3 kg payload
    (the example's sampled PID diverges above 0.5 kg: the sweep's finding)."""
    d = tmp_path_factory.mktemp("payload")
    text = SCENE.read_text()
    assert text.count(PAYLOAD) == 1
    (d / "scene.toml").write_text(text.replace(PAYLOAD, PAYLOAD.replace("0.5", "0.3")))
    return fmu_factory(SCENE), fmu_factory(d / "scene.toml")


def closed_loop(fmu, start, fidelity, steps=800, h=1e-3):
    """The example's decoupled PID (closed_loop.py gains) for `steps` steps:
    u0[1], u0[2], de[1], de[2], tip.dx, tip.dy per step."""
    s = Slave(fmu, start=start, integers={"fidelity": fidelity}, stop_time=steps * h)
    try:
        wb, zeta = 12.0, 0.8
        kp, kd, ki = wb * wb, 2 * zeta * wb, wb ** 3 / 10
        integ = np.zeros(2)
        prev = np.zeros(2)
        rows = []
        for _ in range(steps):
            de = np.array(s.get("de[1]", "de[2]"))
            mee = np.array(s.get("Mee[1,1]", "Mee[1,2]", "Mee[2,1]", "Mee[2,2]")).reshape(2, 2)
            integ += de * h
            v = kp * de + ki * integ + kd * (de - prev) / h
            prev = de
            du = -mee @ v
            s.set(**{"du[1]": du[0], "du[2]": du[1]})
            s.step(h)
            rows.append(s.get("u0[1]", "u0[2]", "de[1]", "de[2]", "tip.dx", "tip.dy"))
        return np.array(rows)
    finally:
        s.close()


@pytest.mark.parametrize("fidelity", [1, 2, 3])
def test_payload_parameter_equals_the_edited_scene_in_the_closed_loop(fmus, fidelity):
    tuned, edited = fmus
    a = closed_loop(tuned, {"masses.tip.m": 0.3}, fidelity)
    b = closed_loop(edited, {}, fidelity)
    nominal = closed_loop(tuned, {}, fidelity)
    scale = np.abs(b).max(axis=0)
    assert np.all(np.abs(a - b).max(axis=0) <= 1e-12 * scale), np.abs(a - b).max(axis=0)
    # the payload matters: u0 shrinks with it, the tip deviation changes
    assert np.abs(a[:, 0]).max() < 0.9 * np.abs(nominal[:, 0]).max()
    assert np.abs(a[:, 4] - nominal[:, 4]).max() > 1e-4


def test_physical_parameters_are_declared_fixed_with_unit_and_range(fmus):
    md = read_model_description(fmus[0])
    v = {x.name: x for x in md.modelVariables}
    for name, unit, start in [
        ("masses.tip.m", "kg", 0.5),
        ("links.upper.EI", "N.m2", 3025.1),
        ("links.fore.EI", "N.m2", 3025.1),
        ("links.upper.damping", "s", 1e-4),
        ("links.fore.damping", "s", 1e-4),
    ]:
        x = v[name]
        assert (x.causality, x.variability, x.initial) == ("parameter", "fixed", "exact"), name
        assert x.unit == unit and float(x.start) == start, name
        assert float(x.min) == 0.0 and float(x.max) == 1e15, name
    assert validate_fmu(str(fmus[0])) == []


def refused_in_initialization_mode(fmu, name, value):
    """Set `name` = `value` in Initialization Mode: the logged messages if
    fmi2SetReal refused it (None if accepted)."""
    md = read_model_description(fmu)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    d = extract(fmu)
    messages = []
    cb = callbacks(messages)
    f = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="range")
    try:
        f.instantiate(callbacks=cb)
        f.setupExperiment(startTime=0.0, stopTime=0.01)
        f.enterInitializationMode()
        try:
            f.setReal([vr[name]], [value])
            return None
        except FMICallException:
            return " ".join(m[2] for m in messages)
    finally:
        f.freeInstance()
        release(cb)
        shutil.rmtree(d, ignore_errors=True)


def test_out_of_range_and_late_sets_are_refused_with_the_reason(fmus):
    m = refused_in_initialization_mode(fmus[0], "masses.tip.m", 2e15)
    assert m and "masses.tip.m = 2000000000000000 kg is above its maximum 1000000000000000 kg" in m, m
    m = refused_in_initialization_mode(fmus[0], "masses.tip.m", -0.5)
    assert m and "masses.tip.m = -0.5 kg is below its minimum 0 kg" in m, m
    m = refused_in_initialization_mode(fmus[0], "links.fore.EI", 0.0)
    assert m and "links.fore.EI must be positive" in m, m
    assert refused_in_initialization_mode(fmus[0], "masses.tip.m", 0.7) is None
    s = Slave(fmus[0], start={"masses.tip.m": 0.7}, stop_time=0.01)
    try:
        s.step(1e-3)
        with pytest.raises(FMICallException):
            s.fmu.setReal([s.vr["masses.tip.m"]], [0.8])
        assert "may not be set in state StepComplete" in " ".join(m[2] for m in s.messages)
        assert s.get("masses.tip.m") == [0.7]
    finally:
        s.close()


def test_simulate_fmu_takes_the_payload_as_a_start_value(fmus):
    t = np.arange(0.0, 0.3, 1e-3)
    u = np.array([(x, 0.0, 0.0) for x in t], dtype=[("time", float), ("du[1]", float), ("du[2]", float)])
    r = {m: simulate_fmu(str(fmus[0]), stop_time=0.3, output_interval=1e-3, input=u,
                         start_values={"fidelity": 2, "masses.tip.m": m}, output=["u0[1]"])
         for m in (0.5, 0.3)}
    e = simulate_fmu(str(fmus[1]), stop_time=0.3, output_interval=1e-3, input=u,
                     start_values={"fidelity": 2}, output=["u0[1]"])
    assert np.array_equal(r[0.3]["u0[1]"], e["u0[1]"])
    assert not np.array_equal(r[0.5]["u0[1]"], e["u0[1]"])
