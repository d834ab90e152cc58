"""Small helpers to drive an FMU with fmpy's FMU2Slave."""
import pathlib
import shutil
import sys

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

# the example importer's logger callbacks (one copy of that ctypes plumbing)
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "examples" / "two_link_planar"))
from closed_loop import callbacks, release  # noqa: E402


def simulate_csv_header(path):
    """(names, units) of the header of a `flexplant simulate` CSV, whose cells
    are `name [unit]` (`tip.x [m]`)."""
    with open(path) as f:
        cells = f.readline().rstrip("\n").split(",")
    return [c.split(" [")[0] for c in cells], [c.split(" [")[1].rstrip("]") for c in cells]


def read_simulate_csv(path):
    """The rows of a `flexplant simulate` CSV as a structured array whose
    field names are the bare column names (`time`, `e[1]`, `tip.x`)."""
    import numpy as np
    names, _ = simulate_csv_header(path)
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return np.rec.fromarrays(data.T, names=names)


class Slave:
    """An instantiated, initialised FMU2Slave plus value references by name.

    messages: (status, category, message) of every logger call.
    """

    def __init__(self, fmu_path, start=None, stop_time=None, start_time=0.0, logging_on=False,
                 integers=None, debug_categories=None, instance_name="pytest"):
        """start: Real start values, integers: Integer/Enumeration start values
        (both set in initialization mode); debug_categories: enabled with
        fmi2SetDebugLogging when logging_on."""
        self.md = read_model_description(fmu_path)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.unzipdir = extract(fmu_path)
        self.fmu = FMU2Slave(
            guid=self.md.guid,
            unzipDirectory=self.unzipdir,
            modelIdentifier=self.md.coSimulation.modelIdentifier,
            instanceName=instance_name,
        )
        self.messages = []
        cb = callbacks(self.messages)
        self._callbacks = cb  # keep alive
        self.fmu.instantiate(callbacks=cb, loggingOn=logging_on)
        if logging_on and debug_categories:
            self.fmu.setDebugLogging(True, debug_categories)
        self.fmu.setupExperiment(startTime=start_time, stopTime=stop_time)
        self.fmu.enterInitializationMode()
        for name, value in (start or {}).items():
            self.fmu.setReal([self.vr[name]], [value])
        for name, value in (integers or {}).items():
            self.fmu.setInteger([self.vr[name]], [value])
        self.fmu.exitInitializationMode()
        self.t = start_time

    def get(self, *names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def set(self, **values):
        names = list(values)
        self.fmu.setReal([self.vr[n] for n in names], [values[n] for n in names])

    def step(self, h):
        self.fmu.doStep(currentCommunicationPoint=self.t, communicationStepSize=h)
        self.t += h

    def close(self):
        try:
            self.fmu.freeInstance()
            release(self._callbacks)
        finally:
            shutil.rmtree(self.unzipdir, ignore_errors=True)
