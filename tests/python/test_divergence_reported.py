"""fmpy sees why a run stopped (issue 13 item 3, issue 11): with logging off
(fmpy's default), a step beyond the validity bound `maxDeviation` ends with
fmi2Discard, the reason reaches fmpy's logger callback, fmi2GetRealStatus
gives the last successful time, and no returned sample is non-finite.
"""
import pathlib

import numpy as np
from fmpy import simulate_fmu

ROOT = pathlib.Path(__file__).resolve().parents[2]
SCENE = ROOT / "examples" / "one_link" / "scene.toml"


def test_a_diverged_step_reaches_the_fmpy_logger_with_logging_off(fmu_factory):
    fmu = fmu_factory(SCENE)
    messages = []

    def logger(env, name, status, category, message):
        messages.append((status, category.decode(), message.decode()))

    # 1e-7 of the validity bounds: the spin-up's bending passes it within
    # the first seconds
    result = simulate_fmu(fmu, start_values={"maxDeviation": 1e-7}, stop_time=5.0,
                          output_interval=0.01, logger=logger, debug_logging=False)
    discards = [m for m in messages if m[0] == 2]
    assert len(discards) == 1, messages
    status, category, text = discards[0]
    assert category == "logStatusDiscard"
    assert "maxDeviation" in text and "exceeds the bound" in text and "t = " in text, text
    # nothing but the reason: the debug categories stay off
    assert len(messages) == 1, messages
    # the result ends at the last successful time, every sample finite
    assert result["time"][-1] < 5.0
    for name in result.dtype.names:
        assert np.all(np.isfinite(result[name])), name


def test_the_last_successful_time_is_that_of_the_discarded_step(fmu_factory):
    from fmpy.fmi2 import fmi2Discard, fmi2LastSuccessfulTime
    from fmu_util import Slave

    s = Slave(fmu_factory(SCENE), start={"maxDeviation": 1e-7}, stop_time=5.0)
    try:
        t, status = 0.0, None
        while t < 5.0:
            try:
                s.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=0.01)
            except Exception as e:  # fmpy raises on a status above fmi2Warning
                status = getattr(e, "status", None)
                break
            t += 0.01
        assert status == fmi2Discard, status
        last = s.fmu.getRealStatus(fmi2LastSuccessfulTime)
        assert abs(last - t) <= 1e-9, (last, t)
        assert any(m[0] == 2 and "maxDeviation" in m[2] for m in s.messages), s.messages
    finally:
        s.close()
