"""Helper for the cross-process state test (run as a subprocess).

save FMU BLOB OUT: run 20 steps, serialise the FMU state to BLOB, run 20 more
                   steps and write their outputs to OUT (.npy).
load FMU BLOB OUT: in a fresh process, deserialise BLOB, restore it, run the
                   same 20 steps and write their outputs to OUT.
"""
import math
import sys

import numpy as np

from fmu_util import Slave

H = 0.05


def steps(s, n):
    out = []
    for _ in range(n):
        s.set(**{"u[1]": math.sin(3.0 * s.t)})
        s.step(H)
        out.append(s.get("y[1]", "y[2]", "dq[1]", "dq[2]", "dqd[1]", "dqd[2]"))
    return np.array(out)


def main(mode, fmu, blob, out):
    s = Slave(fmu, start={"maxStep": 0.01, "rhoInf": 0.7})
    try:
        if mode == "save":
            steps(s, 20)
            state = s.fmu.getFMUstate()
            data = s.fmu.serializeFMUstate(state)
            s.fmu.freeFMUstate(state)
            with open(blob, "wb") as f:
                f.write(bytes(np.array([s.t]).tobytes()) + bytes(data))
        else:
            with open(blob, "rb") as f:
                raw = f.read()
            t = np.frombuffer(raw[:8], dtype=np.float64)[0]
            state = s.fmu.deSerializeFMUstate(raw[8:])
            s.fmu.setFMUstate(state)
            s.fmu.freeFMUstate(state)
            s.t = float(t)
        np.save(out, steps(s, 20))
    finally:
        s.close()


if __name__ == "__main__":
    main(*sys.argv[1:])
